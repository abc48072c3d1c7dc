"""Sink particles (GADGET type 5): point masses that accrete gas (docs/sinks.md).

Gravity. Sinks are left out of the self-gravity tree (and out of the SPH); this module gives
every pair that involves a sink, by direct summation (O(N_sink N) per evaluation) with
GADGET-2's spline softening (Springel 2005, MNRAS 364, 1105, eq. 4) of support
h_s = 2.8 eps_s, eps_s the sink's softening (exactly Newtonian beyond h_s):

- sink-sink pairs: support max(h_a, h_b);
- sink-other pairs: the sink's support h_s (the other particle's softening plays no part, so
  a sink's field is unsoftened beyond h_s whatever the gas softening).

Both rules are symmetric in the pair, so momentum is conserved and the potential energy is the
sum over pairs, each counted once.

Accretion (Bate, Bonnell & Price 1995, MNRAS 277, 362, sec. 2.2). When a gas particle j and a
sink s both end a step at the same time, j is accreted by s if

1. it lies inside the accretion radius: r = |x_j - x_s| < r_acc,s;
2. it is bound to the sink: e = |v_j - v_s|^2 / 2 - G (m_s + m_j) / r < 0;
3. its specific angular momentum about the sink is below that of a circular orbit at r_acc:
   |(x_j - x_s) x (v_j - v_s)| < sqrt(G (m_s + m_j) r_acc,s);
4. of the sinks that pass 1-3, it is the most bound to s (smallest e).

With ``check_bound=False`` only 1 applies (the nearest sink takes the particle). The sink takes
the particles' mass, momentum and angular momentum:

    M = m_s + sum m_j,   X = (m_s x_s + sum m_j x_j) / M,   V = (m_s v_s + sum m_j v_j) / M,
    S_s += m_s x_s x v_s + sum m_j x_j x v_j - M X x V,

S_s the sink's spin (the internal angular momentum of what it swallowed), so the totals of
mass, momentum and angular momentum (orbital plus spins) are unchanged up to round-off. The
accelerations of the step's end merge the same way, M a = m_s a_s + sum m_j a_j, so the
opening half kick that follows moves the same total momentum as it would have without the
merger. The accreted particles leave the run (every array shrinks).

Energy: the accreted gas takes its kinetic energy relative to the merged centre of mass, its
thermal energy and its binding energy into the sink; the module books the difference of
K + U + W before and after each event in ``E_accreted`` (the potential part from the step's
own potentials and a direct sum for the sink's move; the neighbours' thermal energy, which
falls as the particle leaves their density sums, to first order), and :meth:`energy` hands it
to the diagnostics as "internal", so that E_total = K + U + W + E_accreted is conserved.

Timesteps. A sink's step is never longer than the shortest step under way or opening (the
integrator's limiter hook, with the wake-up of a sink mid-step), so every gas particle's step
end finds the sinks synchronised; the gas keeps its own steps. Besides, each particle's step is
at most ``eta`` of the circular orbital period about the sinks,
dt = eta 2 pi / Omega, Omega^2 = sum_s G (m_s + m_i) / (r^2 + eps_s^2)^(3/2) (as the external
point mass, docs/external.md).

Not here: sink creation on the fly, sink-sink mergers, comoving runs and periodic boxes.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from ._jit import njit
from ._softening import SPLINE_SUPPORT_PER_EPS, plummer_pair, spline_pair
from .gravity import direct_at
from .simulation import ForceModule, State

__all__ = ["Sinks", "SINK_TYPE", "DEFAULT_ETA"]

SINK_TYPE = 5  #: GADGET particle type of sinks
DEFAULT_ETA = 0.025  #: fraction of the orbital period about the sinks per step
_NO_LIMIT = np.int64(1) << np.int64(62)


# ---------------------------------------------------------------------------------------------
# kernels


@njit(cache=True, parallel=True)
def _field_of_sinks(pos, targets, tsink, tmass, spos, smass, ssup, G, acc, pot, omega2):
    """Acceleration, potential and Omega^2 from the sinks at the targets; ``tsink[i]`` is the
    target's own sink number (skipped; its support then enters as max(h_a, h_b)) or -1;
    ``tmass`` the target's mass where it counts in the pair's orbital frequency (sinks), else
    0: Omega^2 = sum_k G (m_k + tmass) / (r^2 + eps^2)^(3/2)."""
    ns = spos.shape[0]
    for it in prange(targets.shape[0]):
        i = targets[it]
        me = tsink[it]
        hme = ssup[me] if me >= 0 else 0.0
        ax = 0.0
        ay = 0.0
        az = 0.0
        p = 0.0
        w = 0.0
        for k in range(ns):
            if k == me:
                continue
            dx = pos[i, 0] - spos[k, 0]
            dy = pos[i, 1] - spos[k, 1]
            dz = pos[i, 2] - spos[k, 2]
            r2 = dx * dx + dy * dy + dz * dz
            h = max(ssup[k], hme)
            f, q = spline_pair(r2, h, 1.0 / h if h > 0 else 1e300)
            ax -= G * smass[k] * f * dx
            ay -= G * smass[k] * f * dy
            az -= G * smass[k] * f * dz
            p += G * smass[k] * q
            eps = h / 2.8
            w += G * (smass[k] + tmass[it]) / (r2 + eps * eps) ** 1.5
        acc[it, 0] = ax
        acc[it, 1] = ay
        acc[it, 2] = az
        pot[it] = p
        omega2[it] = w


@njit(cache=True)
def _pair_sum(pos, mass, sup, idx, kernel, G):
    """sum over pairs (a < b) in idx of G m_a m_b phi(r_ab) with support max(h_a, h_b)
    (kernel 0: spline, 1: Plummer with eps = support): the pairs' potential energy."""
    e = 0.0
    for ia in range(idx.shape[0]):
        a = idx[ia]
        for ib in range(ia + 1, idx.shape[0]):
            b = idx[ib]
            dx = pos[a, 0] - pos[b, 0]
            dy = pos[a, 1] - pos[b, 1]
            dz = pos[a, 2] - pos[b, 2]
            r2 = dx * dx + dy * dy + dz * dz
            h = max(sup[a], sup[b])
            if kernel == 0:
                _f, q = spline_pair(r2, h, 1.0 / h if h > 0 else 1e300)
            else:
                _f, q = plummer_pair(r2, h, 0.0)
            e += G * mass[a] * mass[b] * q
    return e


# ---------------------------------------------------------------------------------------------
# the module


def _per_sink(name: str, value, n: int, *, positive: bool) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(value, dtype=np.float64))
    if arr.ndim != 1 or arr.shape[0] not in (1, n):
        raise ValueError(f"sinks.{name}: give one value or one per sink ({n}), got "
                         f"{arr.shape[0]}")
    arr = np.broadcast_to(arr, (n,)).copy()
    bad = ~np.isfinite(arr) | ((arr <= 0) if positive else (arr < 0))
    if bad.any():
        k = int(np.argmax(bad))
        raise ValueError(f"sinks.{name}: sink {k} has {arr[k]!r}; it must be finite and "
                         f"{'> 0' if positive else '>= 0'}")
    return arr


class Sinks(ForceModule):
    """Sink particles: the particles of type 5, with their gravity, accretion and steps.

    Parameters
    ----------
    accretion_radius : r_acc, one value or one per sink (in the order of the type-5 particles);
        0 switches accretion off for that sink.
    softening : Plummer-equivalent eps of the sinks (spline support 2.8 eps), one or per sink.
    G : the gravitational constant.
    eta : a particle's step is at most eta of its circular orbital period about the sinks.
    check_bound : apply Bate, Bonnell & Price's criteria 2-4 (default), or accrete every gas
        particle inside r_acc.
    accrete : False: sinks are point masses that never accrete.

    Attributes after a run: ``spin`` (n_sink, 3), ``accreted_mass`` (n_sink,),
    ``n_accreted`` (n_sink,), ``E_accreted`` (float), ``events`` (accretion events).
    """

    name = "sinks"
    state_exclude = ("_last_w",)

    def __init__(self, *, accretion_radius=0.0, softening=0.0, G: float = 1.0,
                 eta: float = DEFAULT_ETA, check_bound: bool = True, accrete: bool = True):
        for nm, v in (("G", G), ("eta", eta)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"sinks.{nm} must be a finite number > 0, got {v!r}")
        self.G = float(G)
        self.eta = float(eta)
        self.check_bound = bool(check_bound)
        self.accrete_on = bool(accrete)
        self._r_acc_given = accretion_radius
        self._eps_given = softening
        self.r_acc = None
        self.eps = None
        self.spin = None
        self.accreted_mass = None
        self.n_accreted = None
        self.E_accreted = 0.0
        self.events = 0
        #: set by the Simulation: (G, kernel "spline"/"plummer") of the gas-gas self-gravity,
        #: or None when the other particles do not attract each other
        self.pair_gravity = None
        #: set by the Simulation: callables for the energy bookkeeping of accretion
        self.external_potential = None  # x (n, 3) -> Phi (n,)
        self.thermal_energy = None  # gas indices -> u (n,)
        self.removal_energy = None  # gas indices -> the neighbours' thermal energy change

    # ------------------------------------------------------------------ set-up

    def setup(self, particles, *, mode: str) -> None:
        if self.comoving is not None:
            raise ValueError("sinks: sink particles are not available in comoving runs "
                             "(cosmology.enabled = true)")
        s = self.sink_index(particles)
        ns = s.shape[0]
        if ns == 0:
            raise ValueError("sinks: sinks are on but there are no sink particles (type 5) in "
                             "the initial conditions")
        self._particles_ref = particles
        self._last_w = None
        self.r_acc = _per_sink("accretion_radius", self._r_acc_given, ns, positive=False)
        self.eps = _per_sink("softening", self._eps_given, ns, positive=False)
        particles.softening[s] = self.eps
        self.spin = np.zeros((ns, 3))
        self.accreted_mass = np.zeros(ns)
        self.n_accreted = np.zeros(ns, np.int64)
        self.E_accreted = 0.0
        self.events = 0

    @staticmethod
    def sink_index(particles) -> np.ndarray:
        """Indices of the sink particles (type 5), in particle order."""
        return np.flatnonzero(particles.ptype == SINK_TYPE)

    def _support(self):
        return SPLINE_SUPPORT_PER_EPS * self.eps

    # ------------------------------------------------------------------ forces

    def _fields(self, p, active):
        """(acc, pot, Omega^2) of the sinks' pairs at the particles ``active``."""
        s = self.sink_index(p)
        sup = self._support()
        tsink = np.full(active.shape[0], -1, np.int64)
        num = np.full(p.n, -1, np.int64)
        num[s] = np.arange(s.shape[0])
        tsink[:] = num[active]
        na = active.shape[0]
        acc = np.empty((na, 3))
        pot = np.empty(na)
        w = np.empty(na)
        tmass = np.where(tsink >= 0, p.mass[active], 0.0)
        if na:
            _field_of_sinks(p.pos, np.ascontiguousarray(active, np.int64), tsink, tmass,
                            np.ascontiguousarray(p.pos[s]), np.ascontiguousarray(p.mass[s]),
                            sup, self.G, acc, pot, w)
        # the sinks' field from everything else (the tree leaves sinks out)
        is_sink = p.ptype == SINK_TYPE
        for it in np.flatnonzero(tsink >= 0):
            k = tsink[it]
            i = active[it]
            a, q = self._field_at(p, p.pos[i], k, is_sink)
            acc[it] += a
            pot[it] += q
        return acc, pot, w

    def _field_at(self, p, x, k, skip):
        """(acc (3,), pot) at the point x of the particles with skip False, every pair
        softened with sink k's support (:func:`treesph.gravity.direct_at`: max(h_t, h_j)
        with the sources' softening 0)."""
        src = ~skip
        a, q = direct_at(np.asarray(x, dtype=np.float64)[None, :], p.pos[src], p.mass[src], 0.0,
                         target_softening=self.eps[k], G=self.G)
        return a[0], float(q[0])

    def accelerations(self, state: State, active: np.ndarray):
        acc, pot, w = self._fields(state.particles, active)
        self._last_w = (active.copy(), w)  # the timestep of the same evaluation reuses it
        return acc, pot

    def timestep(self, state: State, acc: np.ndarray, active: np.ndarray):
        last = getattr(self, "_last_w", None)
        if last is not None and np.array_equal(last[0], active):
            w = last[1]
        else:
            w = self._fields(state.particles, active)[2]
        with np.errstate(divide="ignore"):
            return (self.eta * 2.0 * math.pi) / np.sqrt(w)

    def limit_steps(self, idx, want, steps):
        """Sinks take the smallest step of all (module docstring); others are not limited."""
        n = steps.shape[0]
        limit = np.full(n, _NO_LIMIT, np.int64)
        s_all = steps.copy()
        s_all[idx] = want
        live = s_all > 0
        if live.any():
            limit[self.sink_index(self._particles_ref)] = int(s_all[live].min())
        return limit

    def energy(self, state: State) -> dict[str, float]:
        p = state.particles
        s = self.sink_index(p)
        is_sink = p.ptype == SINK_TYPE
        # sink-other pairs once each, sink-sink pairs once each
        e_other = 0.0
        for k, i in enumerate(s):
            e_other += p.mass[i] * self._field_at(p, p.pos[i], k, is_sink)[1]
        e_ss = _pair_sum(p.pos, p.mass, self._support_full(p), s, 0, self.G)
        return {"potential": e_other + e_ss, "internal": self.E_accreted}

    def _support_full(self, p):
        sup = np.zeros(p.n)
        sup[self.sink_index(p)] = self._support()
        return sup

    def angular_momentum(self) -> np.ndarray:
        """The sinks' spins (what the diagnostics add to the particles' L)."""
        return self.spin.sum(axis=0) if self.spin is not None else np.zeros(3)

    # ------------------------------------------------------------------ accretion

    def accrete(self, p, closed: np.ndarray, acc: np.ndarray, pot: np.ndarray) -> np.ndarray:
        """Accrete the gas particles of ``closed`` (the particles whose step ends now, with
        positions and velocities at the same time) onto the synchronised sinks; updates the
        sinks' mass, position, velocity, acceleration ``acc`` (the integrator's, (N, 3)) and
        spin, and returns the indices of the particles to remove (sorted)."""
        none = np.empty(0, np.int64)
        if not self.accrete_on or closed.shape[0] == 0:
            return none
        s = self.sink_index(p)
        closed_mask = np.zeros(p.n, np.bool_)
        closed_mask[closed] = True
        ks = np.flatnonzero(closed_mask[s] & (self.r_acc > 0))
        if ks.shape[0] == 0:
            return none
        gas = closed[p.ptype[closed] == 0]
        if gas.shape[0] == 0:
            return none
        best = np.full(gas.shape[0], -1, np.int64)
        best_e = np.full(gas.shape[0], np.inf)
        for k in ks:
            i = s[k]
            dx = p.pos[gas] - p.pos[i]
            r2 = np.einsum("ij,ij->i", dx, dx)
            inside = r2 < self.r_acc[k] ** 2
            if not inside.any():
                continue
            if self.check_bound:
                dv = p.vel[gas] - p.vel[i]
                mu = self.G * (p.mass[i] + p.mass[gas])
                r = np.sqrt(r2)
                e = 0.5 * np.einsum("ij,ij->i", dv, dv) - mu / np.where(r > 0, r, 1e-300)
                jv = np.cross(dx, dv)
                j2 = np.einsum("ij,ij->i", jv, jv)
                ok = inside & (e < 0) & (j2 < mu * self.r_acc[k])
            else:
                e = r2
                ok = inside
            take = ok & (e < best_e)
            best[take] = k
            best_e[take] = e[take]
        hit = best >= 0
        if not hit.any():
            return none
        removed = np.sort(gas[hit])
        self._book_energy_before(p, removed, pot)
        keep_src = np.ones(p.n, np.bool_)
        keep_src[removed] = False
        for k in np.unique(best[hit]):
            i = s[k]
            J = gas[hit & (best == k)]
            keep_src[i] = False
            self._merge(p, i, k, J, acc, keep_src)
            keep_src[i] = True
        self.events += 1
        return removed

    def _sink_potential_at(self, p, i, k, x, keep):
        """Phi at x of every particle with keep (sinks with their pair rule) plus the
        external field: what sink k (index i) feels there, itself excluded."""
        sup = self._support()
        s = self.sink_index(p)
        others = ~keep.copy()
        others[s] = True  # sinks separately
        q = self._field_at(p, x, k, others)[1]
        for k2, i2 in enumerate(s):
            if i2 == i or not keep[i2]:
                continue
            h = max(sup[k], sup[k2])
            d = x - p.pos[i2]
            q += self.G * p.mass[i2] * spline_pair(float(d @ d), h, 1.0 / h if h > 0
                                                   else 1e300)[1]
        if self.external_potential is not None:
            q += float(self.external_potential(x[None, :])[0])
        return q

    def _book_energy_before(self, p, removed, pot):
        """Energy the removed particles take out of K + U + W (their own share; the sinks'
        moves are booked in :meth:`_merge`)."""
        m = p.mass[removed]
        dE = -float(np.dot(m, pot[removed]))  # W loses every pair of theirs, each once
        if self.pair_gravity is not None and removed.shape[0] > 1:
            # ... but pairs among the removed were counted twice
            G, kernel = self.pair_gravity
            sup = p.softening * (SPLINE_SUPPORT_PER_EPS if kernel == "spline" else 1.0)
            dE += _pair_sum(p.pos, p.mass, sup, removed, 0 if kernel == "spline" else 1, G)
        if self.thermal_energy is not None:
            dE -= float(np.dot(m, self.thermal_energy(removed)))
        if self.removal_energy is not None:
            dE += self.removal_energy(removed)  # the neighbours' density (and u) falls
        v = p.vel[removed]
        dE -= 0.5 * float(np.sum(m * np.einsum("ij,ij->i", v, v)))
        self.E_accreted -= dE

    def _merge(self, p, i, k, J, acc, keep):
        """Sink i (number k) takes the particles J (module docstring)."""
        ms = p.mass[i]
        mj = p.mass[J]
        M = ms + mj.sum()
        mx = ms * p.pos[i] + (mj[:, None] * p.pos[J]).sum(axis=0)
        mv = ms * p.vel[i] + (mj[:, None] * p.vel[J]).sum(axis=0)
        L0 = ms * np.cross(p.pos[i], p.vel[i]) + (mj[:, None] * np.cross(p.pos[J], p.vel[J])
                                                  ).sum(axis=0)
        X = mx / M
        V = mv / M
        phi_old = self._sink_potential_at(p, i, k, p.pos[i].copy(), keep)
        phi_new = self._sink_potential_at(p, i, k, X, keep)
        K_old = 0.5 * ms * float(p.vel[i] @ p.vel[i])
        acc[i] = (ms * acc[i] + (mj[:, None] * acc[J]).sum(axis=0)) / M
        p.pos[i] = X
        p.vel[i] = V
        p.mass[i] = M
        self.spin[k] += L0 - M * np.cross(X, V)
        self.accreted_mass[k] += mj.sum()
        self.n_accreted[k] += J.shape[0]
        # K of the sink before and after, its potential energy with the rest before and after
        dE = (0.5 * M * float(V @ V) - K_old) + (M * phi_new - ms * phi_old)
        self.E_accreted -= dE

    # ------------------------------------------------------------------ removal, output

    def remove_particles(self, keep: np.ndarray) -> None:
        """Nothing per particle: the sinks' arrays are per sink, and sinks stay."""

    def snapshot_type_fields(self) -> dict:
        """PartType5 datasets: AccretionRadius, SpinAngularMomentum, AccretedMass,
        NumberOfAccretedParticles (one row per sink, in particle order)."""
        return {SINK_TYPE: {"AccretionRadius": (self.r_acc.copy(), (1, 0, 0)),
                            "SpinAngularMomentum": (self.spin.copy(), (2, 1, -1)),
                            "AccretedMass": (self.accreted_mass.copy(), (0, 1, 0)),
                            "NumberOfAccretedParticles": (self.n_accreted.copy(), (0, 0, 0))}}

    def describe(self) -> str:
        ns = self.r_acc.shape[0] if self.r_acc is not None else 0
        what = ("Bate, Bonnell & Price (1995) criteria" if self.check_bound
                else "every gas particle inside r_acc")
        acc = f"accretion radius {_fmt(self._r_acc_given)} ({what})" if self.accrete_on \
            else "no accretion"
        return (f"sinks: {ns} sink particle(s), {acc}, softening {_fmt(self._eps_given)} "
                f"(spline, Newtonian beyond 2.8 eps), G = {self.G:.6g}, dt <= {self.eta:g} of "
                f"the orbital period about them")


def _fmt(v) -> str:
    a = np.atleast_1d(np.asarray(v, dtype=np.float64))
    return f"{a[0]:g}" if a.size == 1 else "[" + ", ".join(f"{x:g}" for x in a) + "]"
