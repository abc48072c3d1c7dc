"""Relaxing particles to a target density profile by damped SPH forces.

Random sampling of a density profile leaves Poisson noise: at 50-58 neighbours the SPH density
of randomly placed particles scatters by ~50 % rms about the profile. This module moves the
particles, without inertia, until their SPH density rho_i matches a target rho_t(x).

**The force** (``method="log"``, the default) is the steepest descent of

    E = 1/2 sum_i m_i (ln phi_i)^2,      phi_i = rho_i / rho_t(x_i),

which is zero only where every particle has its target density. E is the "thermal energy"
sum m u of a fictitious gas with u_i = (ln phi_i)^2 / 2, so its gradient is the SPH pressure
force with P_i = rho_i^2 du/drho = rho_i ln phi_i (:func:`treesph.hydro.hydro_forces`, grad-h
terms included, no viscosity; Springel & Hernquist 2002 derive that force as the exact gradient
of sum m u) plus the explicit dependence of u on the particle's position through rho_t:

    a_i = -sum_j m_j [ P_i / (Omega_i rho_i^2) grad_i W_ij(h_i) + P_j / (Omega_j rho_j^2)
                      grad_i W_ij(h_j) ]  +  ln phi_i grad ln rho_t(x_i).

In the continuum (grad P / rho = grad ln phi + ln phi grad ln rho) this is
a = -(1 + ln phi) grad ln phi: particles flow from where they are denser than the target to
where they are sparser. Both parts vanish with ln phi, so a particle at its target density
feels no force even at a free surface, and the logarithm keeps a stray particle far outside an
object (phi >> 1) from blowing up its neighbours.

``method="isothermal"`` is Phantom's relax-o-matic force (Phantom: Price et al. 2018, PASA 35,
e031; relax-o-matic: Lau et al. 2022, MNRAS, doi:10.1093/mnras/stac049, appendix C): P = rho
(c = 1) plus a fictitious external force grad ln rho_t that holds the target in hydrostatic
balance. In a periodic box with a
uniform target it is the glass force of :mod:`treesph.ics.glass` (White 1996; Price 2012's
"E0 error" of a disordered set is what orders it). For a bounded object with a sharp edge the
SPH sum of a uniform pressure pushes the surface outwards, so the "log" force is the default.

**The step** is overdamped (Phantom's ``shift_particles``): each iteration every particle moves
by the distance it would cover from rest in one Courant step h/c,

    dx_i = 1/2 (C h_i / c)^2 a_i,      C = ``courant`` (0.7; c = 1),

capped at ``max_shift`` h_i (0.05: the close pairs of a random start would otherwise be thrown
across the kernel). h is re-iterated every step (:func:`treesph.hydro.density` from the
previous h), the centre of mass is kept fixed (the mass-weighted mean shift is removed),
periodic boxes use the minimum image and positions are wrapped back into [0, L).

**Bounded objects need the kernel-smoothed target.** The SPH estimate of an ideal, noise-free
particle set is not rho_true but its kernel average, with h from the same fixed-mass rule
(4 pi/3) h^3 rho = n_ngb m:

    rho_s(x) = integral rho_true(x') W(|x - x'|, h(x)) d^3x'.

It differs from rho_true wherever rho_true curves on the scale h: at a 1/r cusp (rho_s is
finite at the centre), at a sharp edge (rho_s falls to half of rho(R) at R and reaches out to
R + h) and across a thin disc. Relaxing towards rho_true there cannot converge and moves mass
(edge particles stay "too sparse" and pull the interior outwards).
:func:`smoothed_radial_profile` computes rho_s exactly for a spherical profile (the kernel's
shell average is analytic in its first moment, leaving a 1D integral) and
:func:`smoothed_density` for any callable by quadrature over the kernel; :class:`RadialProfile`
and :class:`AxisymmetricProfile` make them targets with an analytic grad ln rho. Checked against
the SPH density of an 8x denser stretched lattice (8x the neighbours, so the same h): 0.1 %
inside, 0.5 % in the outer shell.

**The enclosed mass.** Even with rho_s the edge is not pinned. With h varying, rho_s does not
integrate to M (for Evrard's sphere at N = 1472 and 50 neighbours, int rho_s = 1.15 M: the
kernel tail beyond R holds 0.23 M, while only 0.92 M of it lies inside R), and the outer
particle layer, about h/2 thick at the edge (h(R) = 0.47 R), can sit anywhere in it: relaxed
to rho_s alone, that sphere reached 0.04 % rms but pushed 5.6 % of its mass beyond R (outer
layer moved out by ~0.1 R). :class:`RadialMassConstraint` restores the exact enclosed-mass
profile after every step (the particle of rank k in radius goes to the radius enclosing
(k + 1/2) m, its direction kept; cylindrically for a disc). :func:`relaxed_evrard` and
:func:`relax_disc` use it; the price is a slower fall of the scatter (0.5 % after 400 steps
at N = 1472; docs/relaxation.md).

Scatter is measured as the rms of rho_sph / rho_t - 1 over the moving particles (and over a
``region``, e.g. away from the edges).
"""

from __future__ import annotations

import logging
import math
import numbers
from collections.abc import Callable

import numpy as np

from ..hydro import GasTree, density, hydro_forces
from ..hydro.sph import check_box
from ..kernels import DEFAULT_NGB, W, kernel_id
from ..particles import Particles
from .evrard import evrard, evrard_mass_profile
from .hydro import support_radius

__all__ = [
    "AxisymmetricProfile",
    "RadialMassConstraint",
    "RadialProfile",
    "RelaxInfo",
    "disc_density",
    "disc_target",
    "evrard_target",
    "relax_disc",
    "relax_to_profile",
    "relaxed_evrard",
    "sample_disc",
    "smoothed_density",
    "smoothed_radial_profile",
]

log = logging.getLogger("treesph")

Target = Callable[[np.ndarray], np.ndarray]
_METHODS = ("log", "isothermal")


class RelaxInfo(dict):
    """What :func:`relax_to_profile` measured (a dict).

    rms : (iterations + 1,) rms of rho_sph / rho_t - 1 over the moving particles at every
        iteration (index 0: the input positions);
    rms_region : the same over ``region`` (absent without one);
    rms_initial, rms_final : the first value and the value at the returned positions (those of
        the iteration with the lowest scatter); rms_region_initial, rms_region_final likewise;
    ratio_initial, ratio_final : (N,) rho_sph / rho_t at the input and returned positions;
    region_initial, region_final : the region masks at those positions;
    iterations : steps taken; best_iteration : the one returned; converged : the measured rms
        reached ``tol``; max_shift : (iterations,) the largest |dx| / h of each step;
    com_shift : |centre of mass (returned) - centre of mass (input)| (round-off; periodic
        boxes: of the unwrapped shifts);
    mass_profile_change : open boundaries only: max over r of |M_out(<r) - M_in(<r)| / M, the
        radii taken about the centre of mass (the Kolmogorov-Smirnov distance of the two radial
        mass distributions);
    positions : with ``return_history``, the positions at every iteration.
    """


# ----------------------------------------------------------------------------------------------
# checks


def _finite_positive(name: str, x) -> float:
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, numbers.Real) \
            or not math.isfinite(float(x)) or float(x) <= 0.0:
        raise ValueError(f"{name}: expected a finite number > 0, got {x!r}")
    return float(x)


def _count(name: str, n, lo: int = 0) -> int:
    if isinstance(n, (bool, np.bool_)) or not isinstance(n, numbers.Real) \
            or not float(n).is_integer() or n < lo:
        raise ValueError(f"{name}: expected an integer >= {lo}, got {n!r}")
    return int(n)


def _check_pos(pos, who: str) -> np.ndarray:
    p = np.array(pos, dtype=np.float64)  # a copy: the caller's array is never moved
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 2:
        raise ValueError(f"{who}: pos must have shape (N, 3) with N >= 2, got "
                         f"{np.shape(pos)}")
    bad = ~np.isfinite(p).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{who}: pos of particle index {i} is not finite: {p[i]}")
    return p


def _mask(name: str, m, n: int) -> np.ndarray:
    a = np.asarray(m)
    if a.dtype == np.bool_:
        if a.shape != (n,):
            raise ValueError(f"{name}: a boolean mask must have shape ({n},), got {a.shape}")
        return a.copy()
    if a.size and not np.issubdtype(a.dtype, np.integer):
        raise ValueError(f"{name}: expected a boolean mask or integer indices, got dtype "
                         f"{a.dtype}")
    out = np.zeros(n, dtype=np.bool_)
    if a.size:
        if a.min() < -n or a.max() >= n:
            raise ValueError(f"{name}: index out of range for {n} particles")
        out[a.ravel()] = True
    return out


def _eval_target(target, pos, who: str) -> np.ndarray:
    n = pos.shape[0]
    if callable(target):
        v = np.asarray(target(pos), dtype=np.float64)
        if v.shape != (n,):
            raise ValueError(f"{who}: target_density(pos) must return shape ({n},), got "
                             f"{v.shape}")
    else:
        v = target
    bad = ~(np.isfinite(v) & (v > 0))
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{who}: target_density must be finite and > 0 at every particle; "
                         f"particle index {i} at {pos[i]} has {v[i]!r}")
    return v


def _grad_log(target, pos, h, L) -> np.ndarray:
    """grad ln rho_t at the particles: the target's own ``grad_log`` if it has one, else
    central differences with a step 1e-3 h (periodic axes wrapped)."""
    g = getattr(target, "grad_log", None)
    if g is not None:
        return np.asarray(g(pos), dtype=np.float64)
    out = np.empty_like(pos)
    d = 1e-3 * h
    for a in range(3):
        lo = pos.copy()
        hi = pos.copy()
        lo[:, a] -= d
        hi[:, a] += d
        if L[a] > 0:
            lo[:, a] = np.mod(lo[:, a], L[a])
            hi[:, a] = np.mod(hi[:, a], L[a])
        with np.errstate(divide="ignore", invalid="ignore"):
            out[:, a] = (np.log(_eval_target(target, hi, "relax_to_profile"))
                         - np.log(_eval_target(target, lo, "relax_to_profile"))) / (2.0 * d)
    return out


def _wrap(pos, L):
    for a in range(3):
        if L[a] > 0:
            pos[:, a] = np.mod(pos[:, a], L[a])
            pos[pos[:, a] >= L[a], a] = 0.0  # mod of a tiny negative number can give L
    return pos


def _mass_ks(pos_a, pos_b, m) -> float:
    """max_r |M_a(<r) - M_b(<r)| / M, radii about each set's centre of mass."""
    M = float(m.sum())

    def cdf(p):
        c = (m[:, None] * p).sum(axis=0) / M
        r = np.sqrt(((p - c) ** 2).sum(axis=1))
        o = np.argsort(r)
        return r[o], np.cumsum(m[o]) / M

    ra, ca = cdf(pos_a)
    rb, cb = cdf(pos_b)
    x = np.concatenate([ra, rb])

    def at(r, c):  # the right-continuous step function M(<=x) / M
        i = np.searchsorted(r, x, side="right") - 1
        return np.where(i >= 0, c[np.maximum(i, 0)], 0.0)

    # the difference of two step functions is constant between their jumps: the jumps suffice
    return float(np.max(np.abs(at(ra, ca) - at(rb, cb))))


# ----------------------------------------------------------------------------------------------
# the relaxation


def relax_to_profile(pos, mass, target_density, *, box=None, n_ngb: float | None = None,
                     kernel: str = "cubic", n_iter: int = 300, tol: float = 2e-3,
                     fixed=None, return_history: bool = False, courant: float = 0.7,
                     method: str = "log", max_shift: float = 0.05, region=None,
                     patience: int = 30, h=None,
                     constrain=None) -> tuple[np.ndarray, np.ndarray, RelaxInfo]:
    """Move particles until their SPH density matches ``target_density`` (module docstring).

    Parameters
    ----------
    pos : (N, 3) positions (not modified; inside [0, L) along periodic axes).
    mass : particle masses, (N,) or one number.
    target_density : a vectorised callable rho_t(pos (K, 3)) -> (K,) evaluated at the current
        positions every iteration (may carry ``grad_log(pos) -> (K, 3)``; otherwise grad ln
        rho_t comes from central differences), or an (N,) array of fixed per-particle targets
        (then grad ln rho_t = 0: for uniform targets). Values must be finite and > 0 wherever
        particles go. For bounded objects pass the kernel-smoothed profile
        (:func:`smoothed_radial_profile`, :func:`smoothed_density`).
    box : periodic box (None open, a length, or three lengths with 0 = open).
    n_ngb, kernel : the SPH neighbour number (default DEFAULT_NGB[kernel]) and kernel.
    n_iter : most steps; tol : stop when the rms (over ``region`` if given) falls below it.
    fixed : particles that do not move (bool mask or indices); they still count as neighbours.
    return_history : keep the positions of every iteration in ``info["positions"]``.
    courant : C of the step dx = 1/2 (C h)^2 a; max_shift : largest step, in units of h.
    method : "log" (the default: descent on E = 1/2 sum m (ln phi)^2) or "isothermal"
        (Phantom's relax-o-matic force: P = rho plus grad ln rho_t; in a periodic box with a
        uniform target the glass force of :mod:`treesph.ics.glass`).
    region : where the scatter is measured for ``tol``, the best iteration and
        ``rms_region``: a bool mask / indices, or a callable pos -> bool mask (re-evaluated).
    patience : stop when the measured rms has not improved by 0.1 % for this many steps.
    h : first guesses of the kernel supports (default: from the mean density).
    constrain : optional callable pos -> pos applied after every step (e.g.
        :class:`RadialMassConstraint`, which keeps a sphere's enclosed-mass profile); the
        centre of mass is restored after it (open boundaries).

    Returns (pos, h, info): the positions of the iteration with the lowest measured rms, their
    SPH supports, and a :class:`RelaxInfo`.
    """
    who = "relax_to_profile"
    pos = _check_pos(pos, who)
    n = pos.shape[0]
    m = np.asarray(mass, dtype=np.float64)
    if m.ndim > 1 or (m.ndim == 1 and m.shape != (n,)):
        raise ValueError(f"{who}: mass must be one number or shape ({n},), got {m.shape}")
    m = np.ascontiguousarray(np.broadcast_to(m, (n,)))
    if not np.all(np.isfinite(m) & (m > 0)):
        i = int(np.argmax(~(np.isfinite(m) & (m > 0))))
        raise ValueError(f"{who}: mass must be finite and > 0; particle index {i} has {m[i]!r}")
    if not callable(target_density):
        t = np.asarray(target_density, dtype=np.float64)
        if t.shape != (n,):
            raise ValueError(f"{who}: target_density must be a callable or an array of shape "
                             f"({n},), got shape {t.shape}")
        target_density = t.copy()
    L = check_box(box)
    if np.any(L > 0):
        out = np.zeros(n, np.bool_)
        for a in range(3):
            if L[a] > 0:
                out |= (pos[:, a] < 0) | (pos[:, a] >= L[a])
        if out.any():
            i = int(np.argmax(out))
            raise ValueError(f"{who}: particle index {i} at {pos[i]} lies outside the "
                             f"periodic box {L}")
    kernel_id(kernel)
    ngb = DEFAULT_NGB[kernel] if n_ngb is None else _finite_positive(f"{who}: n_ngb", n_ngb)
    if ngb <= 5:
        raise ValueError(f"{who}: n_ngb must be > 5, got {n_ngb!r}")
    n_iter = _count(f"{who}: n_iter", n_iter)
    patience = _count(f"{who}: patience", patience, 1)
    if isinstance(tol, (bool, np.bool_)) or not isinstance(tol, numbers.Real) \
            or not math.isfinite(float(tol)) or tol < 0:
        raise ValueError(f"{who}: tol must be a finite number >= 0, got {tol!r}")
    courant = _finite_positive(f"{who}: courant", courant)
    max_shift = _finite_positive(f"{who}: max_shift", max_shift)
    if courant > 1.0 or max_shift > 1.0:
        raise ValueError(f"{who}: courant and max_shift must be <= 1, got {courant!r}, "
                         f"{max_shift!r}")
    if method not in _METHODS:
        raise ValueError(f"{who}: method must be one of {', '.join(map(repr, _METHODS))}, "
                         f"got {method!r}")
    if constrain is not None and not callable(constrain):
        raise ValueError(f"{who}: constrain must be a callable pos -> pos, got {constrain!r}")
    moving = ~_mask(f"{who}: fixed", fixed, n) if fixed is not None else np.ones(n, np.bool_)
    if not moving.any():
        raise ValueError(f"{who}: every particle is fixed; nothing to relax")
    if region is not None and not callable(region):
        region = _mask(f"{who}: region", region, n)

    def region_mask(p):
        if region is None:
            return moving
        r = np.asarray(region(p)) if callable(region) else region
        if r.shape != (n,) or r.dtype != np.bool_:
            raise ValueError(f"{who}: region(pos) must return a boolean mask of shape ({n},), "
                             f"got {r.dtype} {r.shape}")
        return r & moving

    m_mov = float(m[moving].sum())
    com0 = (m[:, None] * pos).sum(axis=0) / m.sum()
    pos0 = pos.copy()
    unwrapped_shift = np.zeros(3)  # the mass-weighted mean shift, for com_shift
    rms_all, rms_reg, shifts, history, energy = [], [], [], [], []
    best = (math.inf, -1, None, None, None, None)
    stalled = 0
    first = None
    converged = False
    k = 0
    for k in range(n_iter + 1):
        if return_history:
            history.append(pos.copy())
        h_guess = np.full(n, 1.0) if h is None else h
        gt = GasTree(pos, m, h_guess, box=L)
        res = density(pos, m, h, n_ngb=ngb, kernel=kernel, box=L, gas_tree=gt)
        h = res.h
        rho_t = _eval_target(target_density, pos, who)
        ratio = res.rho / rho_t
        err = ratio - 1.0
        lnphi = np.log(ratio)
        energy.append(0.5 * float(np.dot(m[moving], lnphi[moving] ** 2)))
        reg = region_mask(pos)
        e_all = float(np.sqrt(np.mean(err[moving] ** 2)))
        e_reg = float(np.sqrt(np.mean(err[reg] ** 2))) if reg.any() else math.nan
        rms_all.append(e_all)
        rms_reg.append(e_reg)
        measure = e_reg if region is not None else e_all
        if first is None:
            first = (ratio.copy(), reg.copy())
        if measure < best[0] * (1.0 - 1e-3):
            stalled = 0
        else:
            stalled += 1
        if measure < best[0]:
            best = (measure, k, pos.copy(), h.copy(), ratio.copy(), reg.copy())
        if measure <= tol:
            converged = True
            break
        if k == n_iter or stalled >= patience:
            break
        if method == "log":
            P = res.rho * lnphi  # rho^2 du/drho for u = (ln phi)^2 / 2
        else:
            P = res.rho  # isothermal, c = 1
        acc, _, _ = hydro_forces(gt, np.zeros((n, 3)), m, h, res.rho, res.omega, P,
                                 np.ones(n), gamma=5.0 / 3.0, alpha=0.0, kernel=kernel)
        if callable(target_density):
            g = _grad_log(target_density, pos, h, L)
            acc += (lnphi[:, None] if method == "log" else 1.0) * g
        dx = 0.5 * (courant * h)[:, None] ** 2 * acc
        dn = np.sqrt(np.einsum("ij,ij->i", dx, dx)) / (max_shift * h)
        dx /= np.maximum(dn, 1.0)[:, None]
        dx[~moving] = 0.0
        # keep the centre of mass: remove the mass-weighted mean shift from the moving ones
        mean = (m[moving, None] * dx[moving]).sum(axis=0) / m_mov
        dx[moving] -= mean
        unwrapped_shift += (m[:, None] * dx).sum(axis=0) / m.sum()
        shifts.append(float(np.max(np.sqrt(np.einsum("ij,ij->i", dx, dx)) / h)))
        pos = _wrap(pos + dx, L)
        if constrain is not None:
            pos = _check_pos(constrain(pos), f"{who}: constrain(pos)")
            if pos.shape[0] != n:
                raise ValueError(f"{who}: constrain(pos) changed the particle number")
            pos[~moving] = pos0[~moving]  # fixed particles stay fixed
            if not np.any(L > 0):  # the constraint may move the centre of mass: put it back
                c = (m[:, None] * pos).sum(axis=0) / m.sum()
                pos[moving] -= (c - com0) * (float(m.sum()) / m_mov)
    _, kbest, pbest, hbest, rbest, regbest = best
    info = RelaxInfo(
        rms=np.array(rms_all), iterations=k, best_iteration=kbest, converged=converged,
        rms_initial=rms_all[0], rms_final=rms_all[kbest], ratio_initial=first[0],
        ratio_final=rbest, region_initial=first[1], region_final=regbest,
        max_shift=np.array(shifts), energy=np.array(energy))
    if region is not None:
        info.update(rms_region=np.array(rms_reg), rms_region_initial=rms_reg[0],
                    rms_region_final=rms_reg[kbest])
    if np.any(L > 0):
        info["com_shift"] = float(np.linalg.norm(unwrapped_shift))
    else:
        com = (m[:, None] * pbest).sum(axis=0) / m.sum()
        info["com_shift"] = float(np.linalg.norm(com - com0))
        info["mass_profile_change"] = _mass_ks(pos0, pbest, m)
    if return_history:
        info["positions"] = history[:kbest + 1] if kbest >= 0 else history
    log.info("relax_to_profile: %d particles, rms(rho/rho_t - 1) %.3g -> %.3g in %d steps "
             "(best at %d)", n, rms_all[0], rms_all[kbest], k, kbest)
    return pbest, hbest, info


# ----------------------------------------------------------------------------------------------
# kernel-smoothed targets


def _kernel_moment_table(kernel: str, nq: int = 20001):
    """q and G1(q) = int_0^q W(t, 1) t dt (the kernel's first radial moment at unit support):
    int_a^b W(s, h) s ds = (G1(b/h) - G1(a/h)) / h."""
    q = np.linspace(0.0, 1.0, nq)
    f = np.asarray(W(q, 1.0, kernel)) * q
    g = np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(q))])
    return q, g


class RadialProfile:
    """A spherically symmetric target density tabulated in r (a cubic spline of ln rho, zero
    slope at r = 0), callable on positions: ``rho(pos)``, ``grad_log(pos)``. Beyond the table
    ln rho continues linearly with the last slope (so it stays > 0 and keeps falling).

    Attributes: r, rho (the table), h (the kernel support at each r, if known), centre.
    """

    def __init__(self, r, rho, *, centre=(0.0, 0.0, 0.0), h=None):
        from scipy.interpolate import CubicSpline

        r = np.asarray(r, dtype=np.float64)
        rho = np.asarray(rho, dtype=np.float64)
        if r.ndim != 1 or r.shape != rho.shape or r.size < 4 or np.any(np.diff(r) <= 0) \
                or r[0] < 0:
            raise ValueError("RadialProfile: r must be increasing, >= 0, with >= 4 points and "
                             "rho of the same shape")
        if not np.all(np.isfinite(rho) & (rho > 0)):
            raise ValueError("RadialProfile: rho must be finite and > 0")
        self.r, self.rho = r, rho
        self.h = None if h is None else np.asarray(h, dtype=np.float64)
        self.centre = np.asarray(centre, dtype=np.float64).reshape(3)
        self._s = CubicSpline(r, np.log(rho), bc_type=((1, 0.0), "not-a-knot"))
        self._ds = self._s.derivative()
        self._slope = float(min(self._ds(r[-1]), 0.0))

    def log_rho_r(self, r):
        r = np.asarray(r, dtype=np.float64)
        inside = r <= self.r[-1]
        rc = np.minimum(r, self.r[-1])
        return np.where(inside, self._s(rc), self._s(self.r[-1]) + self._slope * (r - self.r[-1]))

    def dlog_dr(self, r):
        r = np.asarray(r, dtype=np.float64)
        return np.where(r <= self.r[-1], self._ds(np.minimum(r, self.r[-1])), self._slope)

    def __call__(self, pos):
        d = np.asarray(pos, dtype=np.float64) - self.centre
        return np.exp(self.log_rho_r(np.sqrt(np.einsum("ij,ij->i", d, d))))

    def grad_log(self, pos):
        d = np.asarray(pos, dtype=np.float64) - self.centre
        r = np.sqrt(np.einsum("ij,ij->i", d, d))
        with np.errstate(invalid="ignore", divide="ignore"):
            fac = np.where(r > 0, self.dlog_dr(r) / r, 0.0)
        return d * fac[:, None]


def smoothed_radial_profile(rho_of_r: Callable, r_edge: float, mass: float,
                            n_ngb: float | None = None, kernel: str = "cubic", *,
                            centre=(0.0, 0.0, 0.0), n_r: int = 300,
                            n_quad: int = 2000) -> RadialProfile:
    """The SPH (kernel-smoothed) estimate of a spherical profile rho(r) (zero beyond r_edge) for
    particles of mass ``mass``, as a :class:`RadialProfile` on [0, r_edge + 1.5 h(r_edge)].

    rho_s(r) = int rho(x') W(|x - x'|, h) d^3x' with h solving (4 pi/3) h^3 rho_s = n_ngb m
    (the continuum limit of :func:`treesph.hydro.density`). The angular integral over a shell
    r' is analytic, 2 pi r' / (r h) [G1(min((r + r')/h, 1)) - G1(min(|r - r'|/h, 1))] with
    G1(q) = int_0^q W(t, 1) t dt, which leaves one integral over r' (midpoint rule on
    ``n_quad`` cells; the integrand rho(r') r' is bounded for a 1/r cusp). h by bisection in
    ln h (the kernel mass grows monotonically with h).
    """
    who = "smoothed_radial_profile"
    r_edge = _finite_positive(f"{who}: r_edge", r_edge)
    mass = _finite_positive(f"{who}: mass", mass)
    kernel_id(kernel)
    ngb = DEFAULT_NGB[kernel] if n_ngb is None else _finite_positive(f"{who}: n_ngb", n_ngb)
    n_r = _count(f"{who}: n_r", n_r, 8)
    n_quad = _count(f"{who}: n_quad", n_quad, 16)
    qt, gt = _kernel_moment_table(kernel)
    rp = (np.arange(n_quad) + 0.5) * (r_edge / n_quad)
    rho_p = np.asarray(rho_of_r(rp), dtype=np.float64)
    if rho_p.shape != rp.shape or not np.all(np.isfinite(rho_p) & (rho_p >= 0)):
        raise ValueError(f"{who}: rho_of_r must return finite values >= 0 for 0 < r < r_edge")
    wgt = rho_p * rp * (r_edge / n_quad)  # rho(r') r' dr'
    w0 = rho_p * rp * rp * (r_edge / n_quad)  # for r = 0: rho(r') r'^2 dr'
    if not wgt.sum() > 0:
        raise ValueError(f"{who}: rho_of_r has no mass inside r_edge")

    def rho_s(r, h):
        out = np.empty(r.shape)
        for s in range(0, r.size, 64):  # rows of 64 x n_quad
            rr = r[s:s + 64, None]
            hh = h[s:s + 64, None]
            a = np.interp(np.minimum((rr + rp) / hh, 1.0), qt, gt)
            b = np.interp(np.minimum(np.abs(rr - rp) / hh, 1.0), qt, gt)
            with np.errstate(invalid="ignore", divide="ignore"):
                v = 2.0 * math.pi / (rr[:, 0] * hh[:, 0]) * ((a - b) @ wgt)
            small = rr[:, 0] < 1e-9 * r_edge
            if small.any():
                h0 = hh[small, 0]
                wk = np.asarray(W(rp[None, :], h0[:, None], kernel))
                v[small] = 4.0 * math.pi * (wk @ w0)
            out[s:s + 64] = v
        return out

    def solve_h(r):
        lo = np.full(r.shape, 1e-4 * r_edge)
        hi = np.full(r.shape, 20.0 * r_edge)
        target = ngb * mass
        if np.any(4.0 * math.pi / 3.0 * hi ** 3 * rho_s(r, hi) < target):
            raise ValueError(f"{who}: the profile holds fewer than n_ngb = {ngb:g} particles "
                             f"of mass {mass:g}")
        for _ in range(48):  # ln(hi/lo) = 12.2 -> 12.2 / 2^48: h to < 1e-13
            mid = np.sqrt(lo * hi)
            F = 4.0 * math.pi / 3.0 * mid ** 3 * rho_s(r, mid) - target
            lo = np.where(F < 0, mid, lo)
            hi = np.where(F < 0, hi, mid)
        h = np.sqrt(lo * hi)
        return h, rho_s(r, h)

    h_edge, _ = solve_h(np.array([r_edge]))
    r_out = r_edge + 1.5 * float(h_edge[0])
    r = np.linspace(0.0, r_out, n_r)
    h, rs = solve_h(r)
    if not np.all(rs > 0):
        raise ValueError(f"{who}: the smoothed density vanishes inside the table")
    return RadialProfile(r, rs, centre=centre, h=h)


def _quadrature(n_radial: int, n_polar: int, n_azimuth: int, kernel: str):
    """Points u in the unit ball and weights w with sum_s w_s g(u_s) ~ int g(u) W(|u|, 1) d^3u
    (Gauss-Legendre in |u| and cos(theta), uniform in phi); weights normalised to sum 1."""
    xq, wq = np.polynomial.legendre.leggauss(n_radial)
    q = 0.5 * (xq + 1.0)
    wq = 0.5 * wq * q * q * np.asarray(W(q, 1.0, kernel))
    mu, wmu = np.polynomial.legendre.leggauss(n_polar)
    phi = (np.arange(n_azimuth) + 0.5) * (2.0 * math.pi / n_azimuth)
    Q, MU, PHI = np.meshgrid(q, mu, phi, indexing="ij")
    WQ, WMU, _ = np.meshgrid(wq, wmu, phi, indexing="ij")
    s = np.sqrt(1.0 - MU * MU)
    u = np.stack([Q * s * np.cos(PHI), Q * s * np.sin(PHI), Q * MU], axis=-1).reshape(-1, 3)
    w = (WQ * WMU).ravel() * (2.0 * math.pi / n_azimuth)
    return u, w / w.sum()


def smoothed_density(target: Target, points, mass: float, n_ngb: float | None = None,
                     kernel: str = "cubic", *, n_radial: int = 12, n_polar: int = 16,
                     n_azimuth: int = 16, rtol: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    """(rho_s, h) at ``points`` (K, 3): the kernel-smoothed target
    rho_s(x) = int rho_t(x + h u) W(|u|, 1) d^3u with (4 pi/3) h^3 rho_s = n_ngb m, for any
    vectorised callable rho_t (>= 0). Product Gauss quadrature over the kernel (n_radial x
    n_polar x n_azimuth points, polar axis along z: suited to thin discs); h by the Illinois
    (regula falsi) method in ln h to |d ln h| < rtol.
    """
    who = "smoothed_density"
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
        raise ValueError(f"{who}: points must be a finite (K, 3) array, got {pts.shape}")
    mass = _finite_positive(f"{who}: mass", mass)
    kernel_id(kernel)
    ngb = DEFAULT_NGB[kernel] if n_ngb is None else _finite_positive(f"{who}: n_ngb", n_ngb)
    u, w = _quadrature(n_radial, n_polar, n_azimuth, kernel)
    c = math.log(ngb * mass * 3.0 / (4.0 * math.pi))
    chunk = max(1, 2_000_000 // u.shape[0])

    def F(lnh, idx):  # ln((4 pi/3) h^3 rho_s / (n_ngb m)), and rho_s
        h = np.exp(lnh)
        rho = np.empty(idx.size)
        for s in range(0, idx.size, chunk):
            sl = idx[s:s + chunk]
            x = pts[sl, None, :] + h[s:s + chunk, None, None] * u[None, :, :]
            v = np.asarray(target(x.reshape(-1, 3)), dtype=np.float64).reshape(sl.size, -1)
            rho[s:s + chunk] = v @ w
        with np.errstate(divide="ignore"):
            return 3.0 * lnh + np.log(rho) - c, rho

    k = pts.shape[0]
    allidx = np.arange(k)
    rho0 = np.asarray(target(pts), dtype=np.float64)
    if rho0.shape != (k,) or not np.all(np.isfinite(rho0) & (rho0 >= 0)) \
            or not rho0.max() > 0:
        raise ValueError(f"{who}: target must return finite values >= 0 (not all 0) at the "
                         "points")
    # a first guess of h from rho_t at the point, kept within 1e3 of the median (rho_t may
    # vanish, or diverge at a cusp); the bracket search below widens by 4 per try
    med = float(np.median(rho0[rho0 > 0]))
    rho0 = np.clip(rho0, 1e-3 * med, 1e3 * med)
    lnh0 = (c - np.log(rho0)) / 3.0
    # bracket [a, b] with F(a) < 0 < F(b) (F rises with h): widen by factors of 4
    a, b = lnh0 - math.log(2.0), lnh0 + math.log(2.0)
    Fa, _ = F(a, allidx)
    Fb, _ = F(b, allidx)
    for _ in range(60):
        low = Fa >= 0
        high = Fb <= 0
        if not (low.any() or high.any()):
            break
        i = allidx[low]
        if i.size:
            b[i], Fb[i] = a[i], Fa[i]
            a[i] -= math.log(4.0)
            Fa[i], _ = F(a[i], i)
        i = allidx[high & ~low]
        if i.size:
            a[i], Fa[i] = b[i], Fb[i]
            b[i] += math.log(4.0)
            Fb[i], _ = F(b[i], i)
    else:
        raise ValueError(f"{who}: could not bracket h (is the target >= 0 with mass "
                         "around every point?)")
    Fa = np.where(np.isfinite(Fa), Fa, -1e3)  # rho_s = 0 at the small h: far below the root
    # Illinois (regula falsi) on the points not yet converged
    side = np.zeros(k)
    best = np.where(np.abs(Fa) < np.abs(Fb), a, b)
    todo = allidx
    for _ in range(100):
        if todo.size == 0:
            break
        at, bt, fa, fb = a[todo], b[todo], Fa[todo], Fb[todo]
        x = (at * fb - bt * fa) / (fb - fa)
        fx, _ = F(x, todo)
        fx = np.where(np.isfinite(fx), fx, -1e3)
        neg = fx < 0
        st = side[todo]
        a[todo] = np.where(neg, x, at)
        b[todo] = np.where(neg, bt, x)
        Fa[todo] = np.where(neg, fx, np.where(st == 1, 0.5 * fa, fa))
        Fb[todo] = np.where(neg, np.where(st == -1, 0.5 * fb, fb), fx)
        side[todo] = np.where(neg, -1, 1)
        best[todo] = x
        # |F| = |d ln(kernel mass)| >= 3 |d ln h| near the root... and the bracket itself
        done = (np.abs(fx) < 3.0 * rtol) | (b[todo] - a[todo] < rtol)
        todo = todo[~done]
    _, rho = F(best, allidx)
    return rho, np.exp(best)


class AxisymmetricProfile:
    """An axisymmetric target density rho(R, z), mirror-symmetric in z, tabulated on a grid
    (R, zeta >= 0) with zeta = z / z_scale(R) (z itself when ``z_scale`` is None; a disc's
    H(R) makes one table fit a flaring disc), as a bicubic spline of ln rho; callable on
    positions with ``grad_log``. Off the table ln rho continues linearly with the slope at its
    edge (never rising outwards in zeta).

    Attributes: R, zeta, rho (nR, nzeta), h (the kernel supports, if known), centre, z_scale.
    """

    def __init__(self, R, zeta, rho, *, z_scale: Callable | None = None,
                 centre=(0.0, 0.0, 0.0), h=None):
        from scipy.interpolate import RectBivariateSpline

        R = np.asarray(R, dtype=np.float64)
        z = np.asarray(zeta, dtype=np.float64)
        rho = np.asarray(rho, dtype=np.float64)
        if R.ndim != 1 or z.ndim != 1 or rho.shape != (R.size, z.size) or R.size < 4 \
                or z.size < 4 or np.any(np.diff(R) <= 0) or np.any(np.diff(z) <= 0) \
                or R[0] < 0 or z[0] != 0:
            raise ValueError("AxisymmetricProfile: R, zeta increasing (R >= 0, zeta from 0), "
                             ">= 4 points each, rho of shape (len(R), len(zeta))")
        if not np.all(np.isfinite(rho) & (rho > 0)):
            raise ValueError("AxisymmetricProfile: rho must be finite and > 0")
        self.R, self.zeta, self.rho = R, z, rho
        self.z_scale = z_scale
        self.h = None if h is None else np.asarray(h, dtype=np.float64)
        self.centre = np.asarray(centre, dtype=np.float64).reshape(3)
        self._s = RectBivariateSpline(R, z, np.log(rho), kx=3, ky=3)

    def _scale(self, R):
        """z_scale(R) and d ln z_scale / dR (central differences)."""
        if self.z_scale is None:
            return np.ones_like(R), np.zeros_like(R)
        Rp = np.maximum(R, 1e-12)
        d = 1e-5 * Rp
        H = np.asarray(self.z_scale(Rp), dtype=np.float64)
        dl = (np.log(self.z_scale(Rp + d)) - np.log(self.z_scale(Rp - 0.5 * d))) / (1.5 * d)
        return H, dl

    def _parts(self, pos):
        d = np.asarray(pos, dtype=np.float64) - self.centre
        Rc = np.hypot(d[:, 0], d[:, 1])
        H, dlnH = self._scale(Rc)
        az = np.abs(d[:, 2]) / H
        Rk = np.clip(Rc, self.R[0], self.R[-1])
        zk = np.minimum(az, self.zeta[-1])
        f = self._s.ev(Rk, zk)
        fR = self._s.ev(Rk, zk, dx=1)
        fz = self._s.ev(Rk, zk, dy=1)
        fz = np.where(az > self.zeta[-1], np.minimum(fz, 0.0), fz)
        fR = np.where((Rc < self.R[0]) | (Rc > self.R[-1]), np.minimum(fR * np.sign(
            Rc - Rk), 0.0) * np.sign(Rc - Rk), fR)
        f = f + fR * (Rc - Rk) + fz * (az - zk)
        # d/dR at fixed z = d/dR at fixed zeta - zeta dlnH/dR d/dzeta; d/dz = (1/H) d/dzeta
        return d, Rc, f, fR - az * dlnH * fz, fz / H

    def __call__(self, pos):
        return np.exp(self._parts(pos)[2])

    def grad_log(self, pos):
        d, Rc, _, gR, gz = self._parts(pos)
        with np.errstate(invalid="ignore", divide="ignore"):
            c = np.where(Rc > 0, gR / Rc, 0.0)
        return np.stack([d[:, 0] * c, d[:, 1] * c, gz * np.sign(d[:, 2])], axis=1)


class RadialMassConstraint:
    """Keep a sphere's enclosed-mass profile: ``constrain(pos)`` moves the particle of rank k
    in radius (k = 0 .. N-1, equal masses) to the radius r_k = radius_of_mass((k + 1/2) / N)
    along its own direction from ``centre``, so that M(<r) follows the profile to within half a
    particle mass everywhere. ``radius_of_mass``: the inverse of M(<r) / M (vectorised);
    ``weight`` < 1 moves each particle only that fraction of the way. ``cylindrical``: the same
    for the cylindrical radius R (M(<R) of a disc), keeping phi, and z scaled by
    z_scale(R_new) / z_scale(R_old) when ``z_scale`` (e.g. the disc's H(R)) is given."""

    def __init__(self, radius_of_mass: Callable, *, centre=(0.0, 0.0, 0.0),
                 weight: float = 1.0, cylindrical: bool = False,
                 z_scale: Callable | None = None):
        if not callable(radius_of_mass):
            raise ValueError(f"RadialMassConstraint: radius_of_mass must be callable, got "
                             f"{radius_of_mass!r}")
        w = _finite_positive("RadialMassConstraint: weight", weight)
        if w > 1.0:
            raise ValueError(f"RadialMassConstraint: weight must be in (0, 1], got {weight!r}")
        self.radius_of_mass, self.weight = radius_of_mass, w
        self.cylindrical, self.z_scale = bool(cylindrical), z_scale
        self.centre = np.asarray(centre, dtype=np.float64).reshape(3)

    def __call__(self, pos):
        d = np.asarray(pos, dtype=np.float64) - self.centre
        n = d.shape[0]
        if self.cylindrical:
            R = np.hypot(d[:, 0], d[:, 1])
            rank = np.empty(n)
            rank[np.argsort(R, kind="stable")] = np.arange(n)
            Rt = np.asarray(self.radius_of_mass((rank + 0.5) / n), dtype=np.float64)
            Rn = (1.0 - self.weight) * R + self.weight * Rt
            with np.errstate(invalid="ignore", divide="ignore"):
                f = np.where(R > 0, Rn / R, 1.0)
                fz = (np.asarray(self.z_scale(Rn)) / np.asarray(self.z_scale(R))
                      if self.z_scale is not None else 1.0)
            out = d * f[:, None]
            out[:, 2] = d[:, 2] * fz
            return self.centre + out
        r = np.sqrt(np.einsum("ij,ij->i", d, d))
        rank = np.empty(n)
        rank[np.argsort(r, kind="stable")] = np.arange(n)
        rt = np.asarray(self.radius_of_mass((rank + 0.5) / n), dtype=np.float64)
        rn = (1.0 - self.weight) * r + self.weight * rt
        with np.errstate(invalid="ignore", divide="ignore"):
            f = np.where(r > 0, rn / r, 1.0)
        return self.centre + d * f[:, None]


# ----------------------------------------------------------------------------------------------
# Evrard's sphere


def evrard_target(n: int, *, M: float = 1.0, R: float = 1.0, n_ngb: float | None = None,
                  kernel: str = "cubic") -> RadialProfile:
    """The kernel-smoothed Evrard profile rho = M / (2 pi R^2 r) (r < R) for n particles of mass
    M/n (:func:`smoothed_radial_profile`)."""
    M = _finite_positive("evrard_target: M", M)
    R = _finite_positive("evrard_target: R", R)
    n = _count("evrard_target: n", n, 2)
    return smoothed_radial_profile(lambda r: M / (2.0 * math.pi * R * R * r) + 0.0 * r, R,
                                   M / n, n_ngb, kernel)


def _enclosed_error(pos, m, M, R):
    """max over r = 0.01 R .. R of |M(<r) - M (r/R)^2| / M about the origin, and M(<R) / M."""
    r = np.sqrt(np.einsum("ij,ij->i", pos, pos))
    rs = np.sort(r)
    grid = np.linspace(0.01, 1.0, 100) * R
    Mr = np.searchsorted(rs, grid, side="right") * (float(m[0]) if np.ndim(m) else m) / M
    return float(np.max(np.abs(Mr - evrard_mass_profile(grid, 1.0, R)))), float(Mr[-1])


def relaxed_evrard(n: int = 1472, *, M: float = 1.0, R: float = 1.0, u0: float | None = None,
                   G: float = 1.0, seed: int = 0, softening: float | None = None,
                   kernel: str = "cubic", n_ngb: float | None = None, start: str = "random",
                   n_iter: int = 300, tol: float = 0.0, method: str = "log",
                   courant: float = 0.7, keep_mass_profile: bool = True,
                   report: dict | None = None) -> Particles:
    """Evrard's sphere (:func:`treesph.ics.evrard.evrard`) relaxed to its kernel-smoothed
    profile (IC type "evrard_relaxed").

    ``start`` ("random" or "lattice") is sampled, shifted so that its centre of mass is the
    origin (the profile's centre) and relaxed with :func:`relax_to_profile` towards
    :func:`evrard_target`; with ``keep_mass_profile`` (default) a
    :class:`RadialMassConstraint` holds M(<r) = M (r/R)^2 after every step. The scatter that
    picks the returned iteration is measured for r < R - h(R) (inside the edge's kernel);
    ``tol`` = 0 runs until it stops falling (30 steps without a 0.1 % gain) or ``n_iter``.
    u = u0, v = 0 as the unrelaxed sphere; ``rho`` and ``h`` are the relaxed SPH values; the
    centre of mass stays at the origin. ``report`` (a dict) receives the
    :class:`RelaxInfo` figures plus ``mass_error_initial``/``final`` (max over r = 0.01 R .. R
    of |M(<r) - M (r/R)^2| / M), ``mass_inside_R_initial``/``final`` (M(<R) / M),
    ``r_region`` and ``h_edge``.
    """
    ic = evrard(n, M=M, R=R, u0=u0, G=G, seed=seed, softening=softening, method=start,
                kernel=kernel, n_ngb=n_ngb)
    if not isinstance(keep_mass_profile, (bool, np.bool_)):
        raise ValueError(f"relaxed_evrard: keep_mass_profile must be True or False, got "
                         f"{keep_mass_profile!r}")
    ngb = DEFAULT_NGB[kernel] if n_ngb is None else float(n_ngb)
    m = ic.mass
    pos = ic.pos - (m[:, None] * ic.pos).sum(axis=0) / m.sum()
    target = evrard_target(ic.n, M=M, R=R, n_ngb=ngb, kernel=kernel)
    h_edge = float(np.interp(R, target.r, target.h))
    r_in = R - h_edge

    def region(p):
        return np.einsum("ij,ij->i", p, p) < r_in * r_in

    constrain = RadialMassConstraint(lambda f: R * np.sqrt(f)) if keep_mass_profile else None
    e0, in0 = _enclosed_error(pos, m, M, R)
    h0 = support_radius(m, target(pos), ngb)
    p, h, info = relax_to_profile(pos, m, target, n_ngb=ngb, kernel=kernel, n_iter=n_iter,
                                  tol=tol, method=method, courant=courant, region=region,
                                  h=h0, constrain=constrain)
    e1, in1 = _enclosed_error(p, m, M, R)
    rho = info["ratio_final"] * target(p)
    if report is not None:
        report.update({k: v for k, v in info.items() if k != "positions"})
        report.update(mass_error_initial=e0, mass_error_final=e1, mass_inside_R_initial=in0,
                      mass_inside_R_final=in1, r_region=r_in, h_edge=h_edge)
    log.info("relaxed_evrard: n = %d, rms(rho/rho_s - 1) for r < %.3g: %.3g -> %.3g; "
             "max |dM(<r)|/M %.3g -> %.3g", n, r_in, info["rms_region_initial"],
             info["rms_region_final"], e0, e1)
    return Particles(pos=p, vel=np.zeros_like(p), mass=m.copy(), ptype=ic.ptype.copy(),
                     softening=ic.softening.copy(), u=ic.u.copy(), rho=rho, h=h)


# ----------------------------------------------------------------------------------------------
# a locally isothermal disc


def _disc_params(M, p, R_in, R_out, H_R, q, R0):
    who = "disc"
    M = _finite_positive(f"{who}: M", M)
    R_in = _finite_positive(f"{who}: R_in", R_in)
    R_out = _finite_positive(f"{who}: R_out", R_out)
    H_R = _finite_positive(f"{who}: H_R", H_R)
    R0 = _finite_positive(f"{who}: R0", R0)
    for name, v in (("p", p), ("q", q)):
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real) \
                or not math.isfinite(float(v)):
            raise ValueError(f"{who}: {name} must be a finite number, got {v!r}")
    if not R_out > R_in:
        raise ValueError(f"{who}: need R_out > R_in, got {R_in!r}, {R_out!r}")
    return M, float(p), R_in, R_out, H_R, float(q), R0


def _sigma0(M, p, R_in, R_out, R0):
    # M = 2 pi Sigma0 R0^p int R^(1-p) dR
    if abs(p - 2.0) < 1e-12:
        I = math.log(R_out / R_in)
    else:
        I = (R_out ** (2.0 - p) - R_in ** (2.0 - p)) / (2.0 - p)
    return M / (2.0 * math.pi * R0 ** p * I)


def disc_density(pos, *, M: float = 1.0, p: float = 1.0, R_in: float = 0.5,
                 R_out: float = 2.0, H_R: float = 0.1, q: float = 0.25,
                 R0: float = 1.0) -> np.ndarray:
    """rho(R, z) = Sigma(R) / (sqrt(2 pi) H) exp(-z^2 / (2 H^2)) of a locally isothermal disc:
    Sigma = Sigma0 (R/R0)^-p for R_in <= R < R_out (0 outside), total mass M;
    H = c_s / Omega = H_R R0 (R/R0)^(3/2 - q) for c_s ∝ R^-q and Keplerian Omega ∝ R^-3/2."""
    M, p, R_in, R_out, H_R, q, R0 = _disc_params(M, p, R_in, R_out, H_R, q, R0)
    x = np.asarray(pos, dtype=np.float64)
    R = np.hypot(x[..., 0], x[..., 1])
    Rs = np.clip(R, R_in, R_out)
    H = H_R * R0 * (Rs / R0) ** (1.5 - q)
    sig = _sigma0(M, p, R_in, R_out, R0) * (Rs / R0) ** (-p)
    rho = sig / (math.sqrt(2.0 * math.pi) * H) * np.exp(-0.5 * (x[..., 2] / H) ** 2)
    return np.where((R >= R_in) & (R < R_out), rho, 0.0)


def sample_disc(n: int, *, seed: int = 0, M: float = 1.0, p: float = 1.0, R_in: float = 0.5,
                R_out: float = 2.0, H_R: float = 0.1, q: float = 0.25,
                R0: float = 1.0) -> np.ndarray:
    """(n, 3) random positions of :func:`disc_density` (Monte Carlo: R from M(<R) ∝
    R^(2-p) - R_in^(2-p), phi uniform, z Gaussian with the local H)."""
    n = _count("sample_disc: n", n, 2)
    M, p, R_in, R_out, H_R, q, R0 = _disc_params(M, p, R_in, R_out, H_R, q, R0)
    rng = np.random.default_rng(seed)
    X = rng.random(n)
    if abs(p - 2.0) < 1e-12:
        R = R_in * (R_out / R_in) ** X
    else:
        a, b = R_in ** (2.0 - p), R_out ** (2.0 - p)
        R = (a + X * (b - a)) ** (1.0 / (2.0 - p))
    phi = 2.0 * math.pi * rng.random(n)
    H = H_R * R0 * (R / R0) ** (1.5 - q)
    z = H * rng.standard_normal(n)
    return np.stack([R * np.cos(phi), R * np.sin(phi), z], axis=1)


def disc_target(n: int, *, n_ngb: float | None = None, kernel: str = "cubic", M: float = 1.0,
                p: float = 1.0, R_in: float = 0.5, R_out: float = 2.0, H_R: float = 0.1,
                q: float = 0.25, R0: float = 1.0, n_R: int = 64, n_zeta: int = 32,
                zeta_max: float = 6.0, **quadrature) -> AxisymmetricProfile:
    """The kernel-smoothed disc (:func:`smoothed_density` of :func:`disc_density`) for n
    particles of mass M/n, tabulated on n_R x n_zeta points: R from R_in - 1.5 h to R_out +
    1.5 h (h: the midplane supports at the edges), zeta = z / H(R) from 0 to ``zeta_max``."""
    n = _count("disc_target: n", n, 2)
    kw = {"M": M, "p": p, "R_in": R_in, "R_out": R_out, "H_R": H_R, "q": q, "R0": R0}
    _disc_params(**kw)
    m = M / n

    def f(x):
        return disc_density(x, **kw)

    def H(R):
        return H_R * R0 * (np.asarray(R, dtype=np.float64) / R0) ** (1.5 - q)

    edge = np.array([[R_in * 1.0001, 0.0, 0.0], [R_out * 0.9999, 0.0, 0.0]])
    _, he = smoothed_density(f, edge, m, n_ngb, kernel, **quadrature)
    Rg = np.linspace(max(0.05 * R_in, R_in - 1.5 * he[0]), R_out + 1.5 * he[1], n_R)
    zg = np.linspace(0.0, _finite_positive("disc_target: zeta_max", zeta_max), n_zeta)
    G = np.stack(np.meshgrid(Rg, zg, indexing="ij"), axis=-1).reshape(-1, 2)
    pts = np.column_stack([G[:, 0], np.zeros(len(G)), G[:, 1] * H(G[:, 0])])
    rho, h = smoothed_density(f, pts, m, n_ngb, kernel, **quadrature)
    return AxisymmetricProfile(Rg, zg, rho.reshape(n_R, n_zeta), z_scale=H,
                               h=h.reshape(n_R, n_zeta))


def relax_disc(n: int = 5000, *, seed: int = 0, n_ngb: float | None = None,
               kernel: str = "cubic", n_iter: int = 300, tol: float = 0.0, method: str = "log",
               M: float = 1.0, p: float = 1.0, R_in: float = 0.5, R_out: float = 2.0,
               H_R: float = 0.1, q: float = 0.25, R0: float = 1.0,
               target: AxisymmetricProfile | None = None, keep_mass_profile: bool = True,
               return_history: bool = False) -> tuple[np.ndarray, np.ndarray, RelaxInfo]:
    """A randomly sampled disc (:func:`sample_disc`) relaxed to its kernel-smoothed density
    (:func:`disc_target`), with ``keep_mass_profile`` holding M(<R) (a cylindrical
    :class:`RadialMassConstraint`; z scaled with H). The scatter is measured in the disc
    body: R_in + h(R_in) < R < R_out - h(R_out) (h the midplane supports there) and
    |z| < H(R). Returns (pos, h, info)
    as :func:`relax_to_profile`, with info["target"] the smoothed target,
    info["region_bounds"] = (R_lo, R_hi) and info["mass_error_initial"]/["mass_error_final"]
    = max over R of |M(<R) - M_disc(<R)| / M (cylindrical R)."""
    kw = {"M": M, "p": p, "R_in": R_in, "R_out": R_out, "H_R": H_R, "q": q, "R0": R0}
    _disc_params(**kw)
    ngb = DEFAULT_NGB[kernel] if n_ngb is None else float(n_ngb)
    if target is None:
        target = disc_target(n, n_ngb=ngb, kernel=kernel, **kw)
    pos = sample_disc(n, seed=seed, **kw)
    m = np.full(pos.shape[0], M / pos.shape[0])
    pos -= pos.mean(axis=0)
    hmid = target.h[:, 0]
    R_lo = R_in + float(np.interp(R_in, target.R, hmid))
    R_hi = R_out - float(np.interp(R_out, target.R, hmid))

    def region(x):
        R = np.hypot(x[:, 0], x[:, 1])
        H = H_R * R0 * (np.maximum(R, 1e-300) / R0) ** (1.5 - q)
        return (R > R_lo) & (R < R_hi) & (np.abs(x[:, 2]) < H)

    constrain = None
    if keep_mass_profile:
        if abs(p - 2.0) < 1e-12:
            def radius_of_mass(f):
                return R_in * (R_out / R_in) ** f
        else:
            a, b = R_in ** (2.0 - p), R_out ** (2.0 - p)

            def radius_of_mass(f):
                return (a + f * (b - a)) ** (1.0 / (2.0 - p))

        def H(R):
            return H_R * R0 * (np.maximum(R, 1e-300) / R0) ** (1.5 - q)

        constrain = RadialMassConstraint(radius_of_mass, cylindrical=True, z_scale=H)
    h0 = support_radius(m, target(pos), ngb)
    p_, h, info = relax_to_profile(pos, m, target, n_ngb=ngb, kernel=kernel, n_iter=n_iter,
                                   tol=tol, method=method, region=region, h=h0,
                                   return_history=return_history, constrain=constrain)
    info["target"] = target
    info["region_bounds"] = (R_lo, R_hi)
    info["mass_error_initial"] = _disc_mass_error(pos, M, p, R_in, R_out)
    info["mass_error_final"] = _disc_mass_error(p_, M, p, R_in, R_out)
    return p_, h, info


def _disc_mass_error(pos, M, p, R_in, R_out) -> float:
    """max over R of |M(<R) - M_disc(<R)| / M, cylindrical R about the origin."""
    Rs = np.sort(np.hypot(pos[:, 0], pos[:, 1]))
    grid = np.linspace(R_in, R_out, 200)
    Mr = np.searchsorted(Rs, grid, side="right") / Rs.size
    if abs(p - 2.0) < 1e-12:
        exact = np.log(grid / R_in) / math.log(R_out / R_in)
    else:
        exact = (grid ** (2 - p) - R_in ** (2 - p)) / (R_out ** (2 - p) - R_in ** (2 - p))
    return float(np.max(np.abs(Mr - exact)))



def _register() -> None:
    from . import register_ics

    register_ics("evrard_relaxed", relaxed_evrard,
                 {"n": None, "M": "mass", "R": "length", "u0": "specific_energy",
                  "softening": "length", "kernel": None, "n_ngb": None, "start": None,
                  "n_iter": None, "tol": None, "method": None, "courant": None,
                  "keep_mass_profile": None},
                 uses_G=True)


_register()
