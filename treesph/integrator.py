"""Kick-drift-kick leapfrog with individual power-of-two timesteps on an integer timeline.

The scheme is GADGET-2's (Springel 2005, MNRAS 364, 1105, sec. 4): each particle i has a step
dt_i = dt_max / 2^k_i. Over its step [t_b, t_e] it is kicked by half a step with the force at t_b,
drifts with the half-step velocity and is kicked by the second half with the force at t_e:

    v_{1/2} = v_b + a_b dt/2;   x(t) = x_b + v_{1/2} (t - t_b);   v_e = v_{1/2} + a_e dt/2.

Time is an integer tick count: ``2**max_bins`` ticks span dt_max, bin k steps 2**(max_bins - k)
ticks. A step of S ticks may start only at a tick that is a multiple of S, so bins nest: when a
bin-k particle is active, every particle of a deeper bin is too. A particle moves to a smaller
step at any of its own step ends and to a larger one only where that larger bin is
synchronised (tick multiple of the new step). Only active particles get forces and kicks;
everyone is drifted to the current time, and velocities are predicted (v_{1/2} + a (t - t_mid))
for the force callable. See docs/integrator.md.
"""

from __future__ import annotations

import logging
import math
import numbers
from typing import Callable

import numpy as np
from ._jit import njit

from .particles import Particles
from .timestep import (
    MAX_BINS_LIMIT,
    TimestepError,
    bin_kernel,
    check_timesteps,
    gravity_dt_kernel,
)

__all__ = ["BlockLeapfrog", "kick", "drift", "ForcesFn"]

ForcesFn = Callable[[np.ndarray, np.ndarray, np.ndarray, float], tuple]

log = logging.getLogger("treesph")

# The tick counter is rebased (shifted to 0 at a full synchronisation) before it can approach
# 2^63; a full synchronisation happens at least every 2^MAX_BINS_LIMIT ticks.
_REBASE_TICK = 2**61


# ----------------------------------------------------------------------------------------------
# kernels


@njit(cache=True)
def kick(vel, acc, idx, dt):
    """vel[i] += acc[i] * dt[j] for i = idx[j] (per-particle kick lengths)."""
    for j in range(idx.shape[0]):
        i = idx[j]
        d = dt[j]
        vel[i, 0] += acc[i, 0] * d
        vel[i, 1] += acc[i, 1] * d
        vel[i, 2] += acc[i, 2] * d


@njit(cache=True)
def drift(pos, vel, idx, dt):
    """pos[i] += vel[i] * dt for i in idx (one drift length for all)."""
    for j in range(idx.shape[0]):
        i = idx[j]
        pos[i, 0] += vel[i, 0] * dt
        pos[i, 1] += vel[i, 1] * dt
        pos[i, 2] += vel[i, 2] * dt


@njit(cache=True)
def _predict(vel, acc, ti_begin, ti_end, ti_now, dtick, out):
    """out[i] = v_{1/2} + a (t_now - t_mid): the velocity at t_now of a particle mid-step."""
    for i in range(vel.shape[0]):
        # 2 (t_now - t_mid) in ticks, exact in int64
        w = 0.5 * float(2 * ti_now - ti_begin[i] - ti_end[i]) * dtick
        out[i, 0] = vel[i, 0] + acc[i, 0] * w
        out[i, 1] = vel[i, 1] + acc[i, 1] * w
        out[i, 2] = vel[i, 2] + acc[i, 2] * w


@njit(cache=True)
def _predict_w(vel, acc, w, out):
    """out[i] = vel[i] + acc[i] * w[i] (prediction with per-particle kick lengths)."""
    for i in range(vel.shape[0]):
        out[i, 0] = vel[i, 0] + acc[i, 0] * w[i]
        out[i, 1] = vel[i, 1] + acc[i, 1] * w[i]
        out[i, 2] = vel[i, 2] + acc[i, 2] * w[i]


@njit(cache=True)
def _kick_field(f, rate, idx, dt):
    """f[i] += rate[i] * dt[j] for i = idx[j] (a scalar evolved like the velocity)."""
    for j in range(idx.shape[0]):
        i = idx[j]
        f[i] += rate[i] * dt[j]


@njit(cache=True)
def _predict_field(f, rate, ti_begin, ti_end, ti_now, dtick, out):
    """out[i] = f_{1/2} + rate (t_now - t_mid), as :func:`_predict` for velocities."""
    for i in range(f.shape[0]):
        w = 0.5 * float(2 * ti_now - ti_begin[i] - ti_end[i]) * dtick
        out[i] = f[i] + rate[i] * w


@njit(cache=True)
def _next_active(ti_end, out):
    """Smallest step end and the particles ending there; returns (tick, count) with out[:count]."""
    tmin = ti_end[0]
    for i in range(1, ti_end.shape[0]):
        if ti_end[i] < tmin:
            tmin = ti_end[i]
    m = 0
    for i in range(ti_end.shape[0]):
        if ti_end[i] == tmin:
            out[m] = i
            m += 1
    return tmin, m


@njit(cache=True)
def _assign_steps(idx, want, ti, stop, align, max_bins, ti_begin, ti_end, bins, half_dt, dtick):
    """Start new steps at tick ``ti`` for particles idx.

    want[j]: wished step in ticks (a power of two when align). With align, the step is halved
    until ``ti`` is a multiple of it (a larger bin only where it is synchronised) and until it
    ends at or before ``stop``; without align (fixed mode) it is cut to end at ``stop``.
    Returns the number of particles whose step was limited by the alignment rule.
    """
    limited = 0
    for j in range(idx.shape[0]):
        i = idx[j]
        s = want[j]
        if align:
            s0 = s
            while ti % s != 0:
                s >>= 1
            if s != s0:
                limited += 1
            while ti + s > stop:
                s >>= 1
        elif ti + s > stop:
            s = stop - ti
        ti_begin[i] = ti
        ti_end[i] = ti + s
        if align:
            # bin of the step: smallest k with 2^(max_bins-k) <= s (exact for power-of-two
            # steps; a step cut by advance_to counts in the bin of the power of two below it)
            k = max_bins
            p = 1
            while p * 2 <= s and k > 0:
                p *= 2
                k -= 1
            bins[i] = k
        else:
            bins[i] = 0  # fixed mode: one bin
        half_dt[j] = 0.5 * float(s) * dtick
    return limited


# ----------------------------------------------------------------------------------------------
# the integrator


def _check_positive(name, x, allow_none=False):
    if x is None and allow_none:
        return None
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, numbers.Real):
        raise ValueError(f"BlockLeapfrog: {name} must be a number > 0, got {x!r}")
    val = float(x)
    if not (math.isfinite(val) and val > 0.0):
        raise ValueError(f"BlockLeapfrog: {name} must be finite and > 0, got {x!r}")
    return val


class BlockLeapfrog:
    """KDK leapfrog with block (power-of-two) individual timesteps, or one fixed step.

    Parameters
    ----------
    particles : Particles. Its ``pos`` and ``vel`` arrays are advanced in place.
    forces : callable ``forces(pos, vel, active, t) -> (acc_active (n_active, 3),
        pot_active (n_active,))``. ``pos`` are every particle's positions at t, ``vel`` their
        (predicted) velocities at t, ``active`` int64 indices of the particles that need forces.
        The integrator knows nothing of the physics behind it.
    dt_max : the largest step (bin 0). Required in block mode; in fixed mode the default step.
    eta : accuracy parameter of the gravity criterion dt = sqrt(2 eta eps / |a|) (GADGET-2's
        ErrTolIntAccuracy; 0.025 is its usual value).
    eps : softening for the criterion, scalar or (N,); default ``particles.softening``.
    max_bins : depth of the hierarchy; the smallest step is dt_max / 2^max_bins (<= 52).
    dt_min : optional floor; a particle whose criterion falls below it stops the run with a
        TimestepError naming it.
    mode : "block" (individual steps) or "fixed" (every particle every step, dt_fixed).
    dt_fixed : the step in fixed mode (default dt_max).
    timestep_fn : optional ``timestep_fn(pos, vel, acc_active, active, t) -> dt (n_active,)``
        replacing the gravity criterion (e.g. min of Courant and gravity); capped at dt_max.
    t0 : initial time.
    callback : callable ``callback(integrator)`` or a list of them, run after every step.
    fields : optional {name: array (N,)} of scalars evolved with the velocity's kicks (e.g. the
        SPH entropy): each is kicked by its rate over the same half steps, predicted to the
        current time for force evaluations, and corrected with the velocity when a step is
        cut. With fields, ``forces`` is called as ``forces(pos, vel, active, t, predicted)``
        with ``predicted`` {name: (N,) values at t} and returns ``(acc, pot, rates)``, rates
        {name: (n_active,)}.
    limiter : optional ``limiter(idx, want_ticks, step_ticks) -> max_ticks (N,) int64``
        (Saitoh & Makino 2009): called when particles idx open new steps of ``want_ticks``
        (before alignment) with ``step_ticks`` (N,) every particle's current step length;
        returns the largest step each particle may have. Opening steps are cut to it, and steps
        under way that end later than the next multiple of it are cut there (wake-up).

    clock : optional object mapping the timeline variable T (the integrator's "time") to the
        drift and kick lengths, for comoving integration (Springel 2005, sec. 3.2 / GADGET-2's
        drift and kick factors): ``clock.drift(T0, T1)``, ``clock.kick(T0, T1)`` and
        ``clock.field_kick(T0, T1)`` (scalars or arrays) are the integrals of dt / a^2 (for
        positions), dt / a (for the canonical momentum) and dt (for the evolved fields) from
        T0 to T1; T0 > T1 gives the negative integral. None (default): every length is the T
        interval itself. With a clock, ``timestep_fn`` must return steps in T. See
        :class:`treesph.comoving.Clock`.
    restore : optional :meth:`state_dict` of an integrator built with the same settings
        (mode, dt_max, dt_fixed, max_bins, particle count, fields): the new integrator
        continues from it (restart from a checkpoint) instead of evaluating forces at
        construction. ``particles`` and the fields must already hold the checkpoint's values.

    Forces are evaluated for every particle at construction (counted in ``n_force_evals``),
    unless ``restore`` is given.
    """

    def __init__(self, particles: Particles, forces: ForcesFn, *, dt_max=None, eta=0.025,
                 eps=None, max_bins: int = 30, dt_min=None, mode: str = "block", dt_fixed=None,
                 timestep_fn=None, t0: float = 0.0, callback=None, fields=None,
                 limiter=None, clock=None, restore=None):
        if not isinstance(particles, Particles):
            raise ValueError(f"BlockLeapfrog: particles must be a Particles, got {type(particles)}")
        n = particles.n
        if n < 1:
            raise ValueError("BlockLeapfrog: particles is empty (n = 0)")
        if not callable(forces):
            raise ValueError(f"BlockLeapfrog: forces must be callable, got {forces!r}")
        if mode not in ("block", "fixed"):
            raise ValueError(f"BlockLeapfrog: mode must be 'block' or 'fixed', got {mode!r}")
        if isinstance(max_bins, (bool, np.bool_)) or not isinstance(max_bins, numbers.Integral) \
                or not 0 <= int(max_bins) <= MAX_BINS_LIMIT:
            raise ValueError(f"BlockLeapfrog: max_bins must be an integer in 0..{MAX_BINS_LIMIT},"
                             f" got {max_bins!r}")
        if timestep_fn is not None and not callable(timestep_fn):
            raise ValueError(f"BlockLeapfrog: timestep_fn must be callable, got {timestep_fn!r}")
        if isinstance(t0, (bool, np.bool_)) or not isinstance(t0, numbers.Real) \
                or not math.isfinite(float(t0)):
            raise ValueError(f"BlockLeapfrog: t0 must be a finite number, got {t0!r}")

        self.mode = mode
        self.max_bins = int(max_bins)
        if mode == "block":
            if dt_max is None:
                raise ValueError("BlockLeapfrog: dt_max is required in block mode")
            self.dt_max = _check_positive("dt_max", dt_max)
            self.dt_fixed = None
            base = self.dt_max
        else:
            dt_max = _check_positive("dt_max", dt_max, allow_none=True)
            dt_fixed = _check_positive("dt_fixed", dt_fixed, allow_none=True)
            if dt_fixed is None and dt_max is None:
                raise ValueError("BlockLeapfrog: fixed mode needs dt_fixed (or dt_max)")
            self.dt_fixed = dt_fixed if dt_fixed is not None else dt_max
            self.dt_max = self.dt_fixed if dt_max is None else dt_max
            base = self.dt_fixed
        self.dt_min = _check_positive("dt_min", dt_min, allow_none=True)
        if self.dt_min is not None and self.dt_min > self.dt_max:
            raise ValueError(f"BlockLeapfrog: dt_min = {dt_min!r} exceeds dt_max = {self.dt_max!r}")
        self.eta = _check_positive("eta", eta)
        if eps is None:
            eps = particles.softening
        eps_arr = np.asarray(eps, dtype=np.float64)
        if eps_arr.ndim not in (0, 1) or (eps_arr.ndim == 1 and eps_arr.shape != (n,)):
            raise ValueError(f"BlockLeapfrog: eps must be a scalar or shape ({n},), got "
                             f"shape {eps_arr.shape}")
        self._eps = np.ascontiguousarray(np.broadcast_to(eps_arr, (n,)), dtype=np.float64)
        if not np.all(np.isfinite(self._eps)) or np.any(self._eps < 0):
            i = int(np.argmax(~(np.isfinite(self._eps) & (self._eps >= 0))))
            raise ValueError(f"BlockLeapfrog: eps must be finite and >= 0; particle index {i} "
                             f"has {self._eps[i]!r}")
        if mode == "block" and timestep_fn is None and np.any(self._eps <= 0):
            i = int(np.argmax(self._eps <= 0))
            raise ValueError(
                f"BlockLeapfrog: the gravity criterion dt = sqrt(2 eta eps/|a|) needs eps > 0; "
                f"particle index {i} (id {int(particles.ids[i])}) has eps = {self._eps[i]!r} "
                f"(set softening, pass eps=, or give timestep_fn)")

        self.particles = particles
        self._forces = forces
        self._fields: dict[str, np.ndarray] = {}
        for name, arr in (fields or {}).items():
            if not isinstance(arr, np.ndarray) or arr.dtype != np.float64 or arr.shape != (n,) \
                    or not arr.flags.c_contiguous:
                raise ValueError(f"BlockLeapfrog: field {name!r} must be a contiguous float64 "
                                 f"array of shape ({n},)")
            self._fields[name] = arr
        self._rates = {name: np.zeros(n) for name in self._fields}
        self._fpred = {name: np.empty(n) for name in self._fields}
        if limiter is not None and not callable(limiter):
            raise ValueError(f"BlockLeapfrog: limiter must be callable, got {limiter!r}")
        self._limiter = limiter
        if clock is not None and timestep_fn is None:
            raise ValueError("BlockLeapfrog: a clock (comoving integration) needs timestep_fn")
        self._clock = clock
        self.n_woken = 0  # steps cut short by the limiter's wake-up (diagnostic)
        #: fixed mode: particle steps taken longer than their criterion asked (diagnostic)
        self.n_overstepped = 0
        self._timestep_fn = timestep_fn
        self._callbacks: list = []
        self._open_hooks: list = []
        if callback is not None:
            for cb in (callback if isinstance(callback, (list, tuple)) else [callback]):
                self.add_callback(cb)

        # Timeline: 2^max_bins ticks per ``base`` (dt_max, or dt_fixed in fixed mode).
        self._ticks_base = 1 << self.max_bins
        self._dtick = base / float(self._ticks_base)
        self._t0 = float(t0)
        self._ti = 0
        self._ti_begin = np.zeros(n, dtype=np.int64)
        self._ti_end = np.zeros(n, dtype=np.int64)
        self._bins = np.zeros(n, dtype=np.int64)
        self._acc = np.zeros((n, 3))
        self._pot = np.zeros(n)
        self._vpred = np.empty((n, 3))
        self._all = np.arange(n, dtype=np.int64)
        self._active_buf = np.empty(n, dtype=np.int64)
        self._stop = None  # tick advance_to must land on
        self._stop_label = None  # the time the clock reads on arrival at _stop
        self.n_force_evals = 0
        self.n_steps = 0
        self.n_limited = 0  # bin increases deferred by the synchronisation rule (diagnostic)

        if restore is not None:
            self.load_state_dict(restore)
            return
        # Everyone starts synchronised: forces at t0, velocities closed ("pending" an opening).
        for name, f in self._fields.items():
            self._fpred[name][:] = f
        self._evaluate(self._all, self.time, particles.vel)
        self._pending = self._all.copy()
        self._last_active = self._all
        if mode == "block":
            self._bins[:] = self._desired_bins(self._pending)

    # ------------------------------------------------------------------ public state

    @property
    def time(self) -> float:
        """Current time (every particle's position is at this time)."""
        return self._t0 + self._ti * self._dtick

    @property
    def acc(self) -> np.ndarray:
        """Accelerations from each particle's last force evaluation (read-only view)."""
        v = self._acc.view()
        v.flags.writeable = False
        return v

    @property
    def pot(self) -> np.ndarray:
        """Specific potentials from each particle's last force evaluation (read-only view)."""
        v = self._pot.view()
        v.flags.writeable = False
        return v

    @property
    def bins(self) -> np.ndarray:
        """Each particle's bin k (step dt_max / 2^k); a copy."""
        return self._bins.copy()

    @property
    def tick(self) -> int:
        """Current position on the integer timeline (ticks since the last rebase)."""
        return int(self._ti)

    @property
    def dt_tick(self) -> float:
        """Duration of one tick: dt_max / 2^max_bins (dt_fixed / 2^max_bins in fixed mode)."""
        return self._dtick

    @property
    def active(self) -> np.ndarray:
        """Indices of the particles that got forces in the last step (a copy)."""
        return self._last_active.copy()

    def step_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(t_begin, t_end) of each particle's current step (the one just completed for
        particles active in the last step), in time units."""
        return (self._t0 + self._ti_begin * self._dtick, self._t0 + self._ti_end * self._dtick)

    def synchronised(self) -> bool:
        """True when every particle's step ends now and its second half kick is applied:
        positions and velocities are all at ``time`` (energy diagnostics are exact)."""
        return self._pending.shape[0] == self.particles.n

    def bin_histogram(self) -> np.ndarray:
        """Particle count per bin, an int64 array of length max_bins + 1."""
        return np.bincount(self._bins, minlength=self.max_bins + 1)

    def predicted_velocities(self) -> np.ndarray:
        """Every particle's velocity at ``time``: exact for synchronised particles, the
        first-order prediction v_{1/2} + a (t - t_mid) for those mid-step."""
        out = np.empty_like(self.particles.vel)
        self._predict_vel(out)
        if self._pending.shape[0]:
            out[self._pending] = self.particles.vel[self._pending]
        return out

    def add_callback(self, fn) -> None:
        """Run ``fn(integrator)`` after every step (diagnostics, outputs)."""
        if not callable(fn):
            raise ValueError(f"BlockLeapfrog.add_callback: not callable: {fn!r}")
        self._callbacks.append(fn)

    # ------------------------------------------------------------------ stepping

    def add_open_hook(self, fn) -> None:
        """Run ``fn(integrator, opened)`` right after particles ``opened`` (int64 indices)
        open their new steps (after the first half kick, before the drift): positions are at
        :attr:`time` and those particles' velocities half-kicked. A hook may merge and remove
        particles there (sink accretion, :meth:`remove_particles`)."""
        if not callable(fn):
            raise ValueError(f"BlockLeapfrog.add_open_hook: {fn!r} is not callable")
        self._open_hooks.append(fn)

    def step(self) -> int:
        """Advance to the next step end of the smallest active bin; returns the active count."""
        if self._pending.shape[0]:
            opened = self._pending
            self._open()
            for fn in self._open_hooks:
                fn(self, opened)
        ti_next, m = _next_active(self._ti_end, self._active_buf)
        active = self._active_buf[:m].copy()
        if ti_next > self._ti:
            if self._clock is None:
                dt_drift = (ti_next - self._ti) * self._dtick
            else:
                dt_drift = self._clock.drift(self.time, self._T(ti_next))
            drift(self.particles.pos, self.particles.vel, self._all, dt_drift)
            self._ti = int(ti_next)
        self._predict_vel(self._vpred)
        self._predict_fields(None)
        self._evaluate(active, self.time, self._vpred)
        self._kick(active, *self._close_lengths(active))  # close: v_e = v_1/2 + a_e dt/2
        self._pending = active
        self._last_active = active
        self.n_steps += 1
        for cb in self._callbacks:
            cb(self)
        return m

    def advance_to(self, t: float) -> None:
        """Integrate to time ``t`` and stop there with every particle synchronised.

        ``t`` is snapped to the nearest tick (a shift of at most half a tick,
        dt_max / 2^(max_bins+1)); steps that would overshoot it are shortened: in block mode by
        halving (so they stay in the hierarchy), in fixed mode by cutting the last step. Steps
        already under way past ``t`` (after a bare ``step()``) are cut to end at ``t``. On
        arrival the clock reads ``t`` exactly and the timeline restarts at tick 0, so the next
        steps align to ``t``.
        """
        if isinstance(t, (bool, np.bool_)) or not isinstance(t, numbers.Real) \
                or not math.isfinite(float(t)):
            raise ValueError(f"advance_to: t must be a finite number, got {t!r}")
        t = float(t)
        now = self.time
        ticks = round((t - now) / self._dtick)
        if ticks < 0:
            raise ValueError(f"advance_to: t = {t!r} is before the current time {now!r}")
        ticks = int(ticks)
        while self._ti + ticks > _REBASE_TICK // 2:
            # too far for one stretch of the int64 timeline: go in synchronised pieces ending at
            # tick 2^60 (a multiple of 2^max_bins, so the bin hierarchy is undisturbed)
            chunk = _REBASE_TICK // 2 - self._ti
            self._advance_ticks(self._ti + chunk, self._t0 + (self._ti + chunk) * self._dtick)
            ticks -= chunk
        self._advance_ticks(self._ti + ticks, t)

    def _advance_ticks(self, stop: int, t_label: float) -> None:
        """Integrate to tick ``stop``, synchronise everyone there, set the clock to t_label."""
        self._truncate_to(stop)
        if stop == self._ti:
            if not self.synchronised():
                self._close_now()
        else:
            self._stop = stop
            self._stop_label = t_label
            try:
                # Every step end is capped at ``stop``, so the step that reaches it activates
                # every particle: arrival means synchronisation.
                while not (self._ti == stop and self.synchronised()):
                    self.step()
            finally:
                self._stop = None
                self._stop_label = None
        self._rebase(t_label)

    @property
    def closed(self) -> np.ndarray:
        """Indices of the particles whose step has just ended (closed, pending the opening
        of their next step): their positions and velocities are at :attr:`time` (a copy)."""
        return np.array(self._pending, dtype=np.int64)

    def remove_particles(self, keep: np.ndarray, fields=None) -> None:
        """Drop the particles where ``keep`` is False from every per-particle array (sink
        accretion). Only particles whose step has just closed (:attr:`closed`) or has just
        opened at the current tick (in an open hook) may go. Call it after the particles
        (``particles.remove(keep)``) and with ``fields`` the owners' new evolved-field arrays
        ({name: (N_new,)}, the same names), since the owners reallocate them."""
        keep = np.asarray(keep)
        n_old = self._ti_begin.shape[0]
        if keep.dtype != np.bool_ or keep.shape != (n_old,):
            raise ValueError(f"BlockLeapfrog.remove_particles: keep must be a boolean mask of "
                             f"shape ({n_old},)")
        gone = np.flatnonzero(~keep)
        pend = self._ti_begin == self._ti  # opened now (or synchronised and closed)
        pend[self._pending] = True
        if not pend[gone].all():
            i = int(gone[np.argmin(pend[gone])])
            raise ValueError(f"BlockLeapfrog.remove_particles: particle index {i} is mid-step; "
                             f"only particles whose step has just closed can be removed")
        n = int(keep.sum())
        if self.particles.n != n:
            raise ValueError(f"BlockLeapfrog.remove_particles: the particles hold "
                             f"{self.particles.n}, the mask keeps {n}: remove them first")
        if n < 1:
            raise ValueError("BlockLeapfrog.remove_particles: no particle would be left")
        new_index = np.cumsum(keep) - 1

        def remap(idx):
            idx = np.asarray(idx, dtype=np.int64)
            return np.ascontiguousarray(new_index[idx[keep[idx]]])

        self._ti_begin = np.ascontiguousarray(self._ti_begin[keep])
        self._ti_end = np.ascontiguousarray(self._ti_end[keep])
        self._bins = np.ascontiguousarray(self._bins[keep])
        self._acc = np.ascontiguousarray(self._acc[keep])
        self._pot = np.ascontiguousarray(self._pot[keep])
        self._eps = np.ascontiguousarray(self._eps[keep])
        self._vpred = np.empty((n, 3))
        self._all = np.arange(n, dtype=np.int64)
        self._active_buf = np.empty(n, dtype=np.int64)
        self._pending = remap(self._pending)
        self._last_active = remap(self._last_active)
        fields = dict(fields or {})
        if sorted(fields) != sorted(self._fields):
            raise ValueError(f"BlockLeapfrog.remove_particles: fields {sorted(fields)} given, "
                             f"{sorted(self._fields)} evolved")
        for name in self._fields:
            f = fields[name]
            if not isinstance(f, np.ndarray) or f.dtype != np.float64 or f.shape != (n,) \
                    or not f.flags.c_contiguous:
                raise ValueError(f"BlockLeapfrog.remove_particles: field {name!r} must be a "
                                 f"contiguous float64 array of shape ({n},)")
            self._fields[name] = f
            self._rates[name] = np.ascontiguousarray(self._rates[name][keep])
            self._fpred[name] = np.empty(n)

    # ------------------------------------------------------------------ checkpoints

    def state_dict(self) -> dict:
        """Everything needed to continue this integration bitwise (copies): the integer
        timeline (t0, tick, tick length), each particle's step bounds, bin, last acceleration
        and potential, the set pending an opening kick, an ``advance_to`` under way (its
        target tick and clock label), the counters, and the evolved fields with their rates.

        Positions and velocities are the particles' (saved with them); callbacks, the force,
        timestep and limiter callables are not state. Valid after any ``step()`` (and inside
        a callback); see :meth:`resume_advance`.
        """
        return {
            "n": int(self.particles.n), "mode": self.mode, "max_bins": int(self.max_bins),
            "dt_max": float(self.dt_max),
            "dt_fixed": None if self.dt_fixed is None else float(self.dt_fixed),
            "dtick": float(self._dtick), "t0": float(self._t0), "ti": int(self._ti),
            "ti_begin": self._ti_begin.copy(), "ti_end": self._ti_end.copy(),
            "bins": self._bins.copy(), "acc": self._acc.copy(), "pot": self._pot.copy(),
            "eps": self._eps.copy(),
            "pending": np.array(self._pending, dtype=np.int64),
            "last_active": np.array(self._last_active, dtype=np.int64),
            "stop": None if self._stop is None else int(self._stop),
            "stop_label": None if self._stop_label is None else float(self._stop_label),
            "n_steps": int(self.n_steps), "n_force_evals": int(self.n_force_evals),
            "n_limited": int(self.n_limited), "n_woken": int(self.n_woken),
            "fields": {k: v.copy() for k, v in self._fields.items()},
            "rates": {k: v.copy() for k, v in self._rates.items()},
        }

    def load_state_dict(self, state) -> None:
        """Continue from :meth:`state_dict` of an integrator with the same settings.

        Raises ValueError naming the first setting (mode, max_bins, dt_max, dt_fixed, the tick
        length, the particle count, the field names) or array that does not match. Fields are
        restored in place (their owners keep their references).
        """
        n = self.particles.n

        def bad(what, got, want):
            raise ValueError(f"BlockLeapfrog.load_state_dict: {what} is {got!r} in the saved "
                             f"state but {want!r} here")

        for key, want in (("n", n), ("mode", self.mode), ("max_bins", self.max_bins),
                          ("dt_max", self.dt_max), ("dt_fixed", self.dt_fixed),
                          ("dtick", self._dtick)):
            if key not in state:
                raise ValueError(f"BlockLeapfrog.load_state_dict: the saved state lacks {key!r}")
            if state[key] != want:
                bad(key, state[key], want)
        if sorted(state["fields"]) != sorted(self._fields):
            bad("the set of evolved fields", sorted(state["fields"]), sorted(self._fields))

        def arr(key, src, dtype, shape):
            a = np.asarray(src)
            if a.dtype != dtype or a.shape != shape:
                raise ValueError(f"BlockLeapfrog.load_state_dict: {key} has dtype {a.dtype} "
                                 f"and shape {a.shape}; expected {np.dtype(dtype)} {shape}")
            return a

        def index(key):
            a = np.asarray(state[key])
            if a.dtype != np.int64 or a.ndim != 1 or (a.size and (a.min() < 0 or a.max() >= n)):
                raise ValueError(f"BlockLeapfrog.load_state_dict: {key} must be int64 indices "
                                 f"in [0, {n})")
            return a.copy()

        for key, dst, dtype, shape in (("ti_begin", self._ti_begin, np.int64, (n,)),
                                       ("ti_end", self._ti_end, np.int64, (n,)),
                                       ("bins", self._bins, np.int64, (n,)),
                                       ("acc", self._acc, np.float64, (n, 3)),
                                       ("pot", self._pot, np.float64, (n,))):
            dst[...] = arr(key, state[key], dtype, shape)
        self._eps = arr("eps", state["eps"], np.float64, (n,)).copy()  # may be a read-only view
        for name, f in self._fields.items():
            f[...] = arr(f"field {name!r}", state["fields"][name], np.float64, (n,))
            self._rates[name][...] = arr(f"rate of {name!r}", state["rates"][name],
                                         np.float64, (n,))
            self._fpred[name][:] = f
        self._pending = index("pending")
        self._last_active = index("last_active")
        self._t0 = float(state["t0"])
        self._ti = int(state["ti"])
        self._stop = None if state["stop"] is None else int(state["stop"])
        self._stop_label = None if state["stop_label"] is None else float(state["stop_label"])
        self.n_steps = int(state["n_steps"])
        self.n_force_evals = int(state["n_force_evals"])
        self.n_limited = int(state["n_limited"])
        self.n_woken = int(state["n_woken"])

    def resume_advance(self) -> bool:
        """Finish the ``advance_to`` that was under way when the restored state was saved
        (inside a step callback): integrate to its target tick and synchronise there, exactly
        as the interrupted call would have, clock label included. Returns False and does
        nothing when none was under way. (An ``advance_to`` longer than 2^60 ticks, done in
        pieces, continues only to the end of its current piece: call ``advance_to`` again.)
        """
        if self._stop is None:
            return False
        stop, label = self._stop, self._stop_label
        self._stop = None
        self._stop_label = None
        self._advance_ticks(stop, label)
        return True

    # ------------------------------------------------------------------ internals

    def _kick(self, idx, dt, dt_fields=None):
        kick(self.particles.vel, self._acc, idx, dt)
        dtf = dt if dt_fields is None else dt_fields
        for name, f in self._fields.items():
            _kick_field(f, self._rates[name], idx, dtf)

    def _T(self, ti):
        """The timeline variable at tick(s) ti (float; half ticks allowed)."""
        return self._t0 + ti * self._dtick

    def _close_lengths(self, idx):
        """Second-half kick lengths (velocity, fields) of particles idx: t_mid -> t_end."""
        tb = self._ti_begin[idx]
        te = self._ti_end[idx]
        if self._clock is None:
            return 0.5 * (te - tb) * self._dtick, None
        tm = self._T(0.5 * (tb + te))
        t1 = self._T(te)
        return self._clock.kick(tm, t1), self._clock.field_kick(tm, t1)

    def _predict_vel(self, out):
        """Every particle's velocity predicted to the current tick (from mid-step)."""
        if self._clock is None:
            _predict(self.particles.vel, self._acc, self._ti_begin, self._ti_end, self._ti,
                     self._dtick, out)
            return
        tm = self._T(0.5 * (self._ti_begin + self._ti_end))
        w = self._clock.kick(tm, np.full(tm.shape, self.time))
        _predict_w(self.particles.vel, self._acc, w, out)

    def _predict_fields(self, closed):
        """Predicted fields at the current tick (``closed``: particles already synchronised,
        None for the pending set)."""
        closed = self._pending if closed is None else closed
        w = None
        if self._clock is not None and self._fields:
            tm = self._T(0.5 * (self._ti_begin + self._ti_end))
            w = self._clock.field_kick(tm, np.full(tm.shape, self.time))
        for name, f in self._fields.items():
            out = self._fpred[name]
            if w is None:
                _predict_field(f, self._rates[name], self._ti_begin, self._ti_end, self._ti,
                               self._dtick, out)
            else:
                np.add(f, self._rates[name] * w, out=out)
            if closed.shape[0]:
                out[closed] = f[closed]

    def _evaluate(self, active, t, vel):
        if self._fields:
            acc_a, pot_a, rates = self._forces(self.particles.pos, vel, active, t, self._fpred)
            for name in self._fields:
                r = np.asarray(rates[name], dtype=np.float64)
                if r.shape != active.shape or not np.isfinite(r).all():
                    raise ValueError(f"forces returned a rate for field {name!r} of shape "
                                     f"{r.shape} or non-finite values; expected "
                                     f"{active.shape} finite")
                self._rates[name][active] = r
        else:
            acc_a, pot_a = self._forces(self.particles.pos, vel, active, t)
        acc_a = np.asarray(acc_a, dtype=np.float64)
        pot_a = np.asarray(pot_a, dtype=np.float64)
        m = active.shape[0]
        if acc_a.shape != (m, 3) or pot_a.shape != (m,):
            raise ValueError(f"forces returned acc of shape {acc_a.shape} and pot of shape "
                             f"{pot_a.shape}; expected ({m}, 3) and ({m},) for {m} active")
        ok = np.isfinite(acc_a).all(axis=1) & np.isfinite(pot_a)
        if not ok.all():
            j = int(np.argmin(ok))
            i = int(active[j])
            raise ValueError(f"forces returned a non-finite acceleration or potential for "
                             f"particle index {i} (id {int(self.particles.ids[i])}) at t = {t!r}")
        self._acc[active] = acc_a
        self._pot[active] = pot_a
        self.n_force_evals += m

    def _desired_bins(self, idx):
        """Bins wished by the criterion for particles idx (accelerations already current)."""
        t = self.time
        if self._timestep_fn is None:
            dt = np.empty(idx.shape[0])
            gravity_dt_kernel(self._acc, idx, self._eps, self.eta, dt)
        else:
            dt = np.asarray(self._timestep_fn(self.particles.pos, self.particles.vel,
                                              self._acc[idx], idx, t), dtype=np.float64)
            if dt.shape != idx.shape:
                raise ValueError(f"timestep_fn returned shape {dt.shape}, expected {idx.shape}")
        check_timesteps(dt, idx, self.particles.ids, dt_min=self.dt_min, dt_max=self.dt_max,
                        max_bins=self.max_bins, time=t)
        dt = np.minimum(dt, self.dt_max)
        k = np.empty(idx.shape[0], dtype=np.int64)
        bad = bin_kernel(dt, self.dt_max, self.max_bins, k)
        if bad >= 0:  # check_timesteps rules this out; kept so a bug cannot pass silently
            raise TimestepError(f"particle index {int(idx[bad])}: no bin for dt = {dt[bad]!r}")
        return k

    def _open(self):
        """First half kick for the particles whose step just closed, with their new steps."""
        idx = self._pending
        n = self.particles.n
        if idx.shape[0] == n and self._ti >= _REBASE_TICK:
            self._rebase(self.time)
        stop = self._stop if self._stop is not None else np.iinfo(np.int64).max
        if self.mode == "block":
            k = self._desired_bins(idx)
            want = np.left_shift(np.int64(1), self.max_bins - k)
            align = True
        else:
            want = np.full(idx.shape[0], self._ticks_base, dtype=np.int64)
            align = False
            self._check_fixed_step(idx)
        limit = None
        if self._limiter is not None and self.mode == "block":
            steps = self._ti_end - self._ti_begin
            limit = np.asarray(self._limiter(idx, want, steps), dtype=np.int64)
            if limit.shape != (n,):
                raise ValueError(f"limiter returned shape {limit.shape}, expected ({n},)")
            # a power of two no larger than the limit (at least one tick)
            lim = np.maximum(limit, 1)
            p2 = np.left_shift(np.int64(1), np.floor(np.log2(lim.astype(np.float64))
                                                     ).astype(np.int64))
            p2 = np.where(p2 > lim, p2 >> 1, p2)
            limit = p2
            want = np.minimum(want, limit[idx])
        half = np.empty(idx.shape[0])
        self.n_limited += _assign_steps(idx, want, np.int64(self._ti), np.int64(stop), align,
                                        self.max_bins, self._ti_begin, self._ti_end, self._bins,
                                        half, self._dtick)
        half_f = None
        if self._clock is not None:
            t0 = np.full(idx.shape[0], self.time)
            tm = self._T(0.5 * (self._ti_begin[idx] + self._ti_end[idx]))
            half = self._clock.kick(t0, tm)
            half_f = self._clock.field_kick(t0, tm)
        self._kick(idx, half, half_f)  # open: v_1/2 = v_b + a_b dt/2
        self._pending = np.empty(0, dtype=np.int64)
        if limit is not None:
            self._wake(limit, idx)

    def _check_fixed_step(self, idx):
        """Fixed mode takes dt_fixed whatever the criteria say: count and report (a warning on
        the first step where it happens and every 1000 steps after) the particles whose
        criterion asks for less, instead of ignoring them silently."""
        if self._timestep_fn is not None:
            dt = np.asarray(self._timestep_fn(self.particles.pos, self.particles.vel,
                                              self._acc[idx], idx, self.time), dtype=np.float64)
        else:
            dt = np.empty(idx.shape[0])
            gravity_dt_kernel(self._acc, idx, self._eps, self.eta, dt)
        short = dt < self.dt_fixed * (1.0 - 1e-12)
        k = int(np.count_nonzero(short))
        if not k:
            return
        first = self.n_overstepped == 0
        self.n_overstepped += k
        if first or self.n_steps % 1000 == 0:
            j = int(np.argmin(dt))
            i = int(idx[j])
            log.warning("fixed timestep %.6g is longer than the criteria allow for %d "
                        "particle(s) at t = %.10g (shortest wish %.3g, particle index %d, id "
                        "%d): results there are under-resolved; use timestepping.mode = "
                        "\"block\" or a smaller dt_fixed", self.dt_fixed, k, self.time,
                        float(dt[j]), i, int(self.particles.ids[i]))

    def _wake(self, limit, opened):
        """Cut steps under way (not those just opened) to end at the next multiple of their
        limit after now, where that is earlier than their planned end (Saitoh & Makino 2009's
        wake-up; the cut keeps the step's start, so it is exact as in :meth:`_truncate_to`)."""
        inflight = np.ones(self.particles.n, dtype=np.bool_)
        inflight[opened] = False
        end_new = (self._ti // limit + 1) * limit
        hit = np.nonzero(inflight & (end_new < self._ti_end))[0]
        if hit.shape[0] == 0:
            return
        self._cut(hit, end_new[hit])
        self.n_woken += int(hit.shape[0])

    def _cut(self, over, new_end):
        """Shorten the steps of particles ``over`` (under way) to end at ticks ``new_end``.

        A particle that opened at t_b with v_1/2 = v_b + a_b S/2 and has drifted since is
        re-opened with the shorter step S': v += a_b (S' - S)/2 and x += that change times the
        time drifted since t_b (exactly as if S' had been chosen at t_b); fields likewise.
        """
        tb = self._ti_begin[over]
        s_old = self._ti_end[over] - tb
        s_new = new_end - tb
        if self._clock is None:
            dth = 0.5 * (s_new - s_old) * self._dtick
            dthf = dth
            drifted = (self._ti - tb) * self._dtick
        else:
            m_old = self._T(tb + 0.5 * s_old)
            m_new = self._T(tb + 0.5 * s_new)
            dth = self._clock.kick(m_old, m_new)
            dthf = self._clock.field_kick(m_old, m_new)
            drifted = self._clock.drift(self._T(tb), np.full(tb.shape, self.time))
        dv = self._acc[over] * dth[:, None]
        self.particles.vel[over] += dv
        self.particles.pos[over] += dv * drifted[:, None]
        for name, f in self._fields.items():
            f[over] += self._rates[name][over] * dthf
        self._ti_end[over] = new_end
        return s_new

    def _truncate_to(self, stop):
        """Cut steps under way that end after ``stop`` so that they end there.

        A particle that opened at t_b with v_1/2 = v_b + a_b S/2 and has drifted since is
        re-opened with the shorter step S': v += a_b (S' - S)/2 and x += that change times the
        time drifted since t_b (exactly as if S' had been chosen at t_b). S' = 0 (the step began
        now) undoes the opening and returns the particle to the synchronised set.
        """
        inflight = np.setdiff1d(self._all, self._pending, assume_unique=True)
        over = inflight[self._ti_end[inflight] > stop]
        if over.shape[0] == 0:
            return
        s_new = self._cut(over, np.full(over.shape[0], stop, dtype=np.int64))
        done = over[s_new == 0]
        if done.shape[0]:
            self._pending = np.union1d(self._pending, done)

    def _close_now(self):
        """Force and second half kick, at the current tick, for the steps cut to end now."""
        active = np.setdiff1d(self._all, self._pending, assume_unique=True)
        self._predict_vel(self._vpred)
        self._vpred[self._pending] = self.particles.vel[self._pending]  # already closed
        self._predict_fields(None)
        self._evaluate(active, self.time, self._vpred)
        self._kick(active, *self._close_lengths(active))
        self._pending = self._all.copy()
        self._last_active = active
        self.n_steps += 1
        for cb in self._callbacks:
            cb(self)

    def _rebase(self, t_now):
        """Restart the timeline at tick 0 with the clock at ``t_now`` (all synchronised)."""
        self._ti_begin -= self._ti
        self._ti_end -= self._ti
        self._ti = 0
        self._t0 = float(t_now)
