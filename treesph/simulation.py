"""A run: the force modules a scene needs, the block-timestep leapfrog, snapshots, diagnostics.

``Simulation.from_config(cfg)`` builds the initial conditions, switches on only the physics
the parameters ask for (DESIGN.md, "model only what a scene needs") and runs
:class:`treesph.integrator.BlockLeapfrog` from t_begin to t_end:

- snapshots ``DIR/<snapshot_base>_NNN.hdf5`` (GADGET's naming, NNN counting the output times
  from 000) at exactly the configured output times, each echoing the resolved parameters;
- ``DIR/diagnostics.csv`` (columns :data:`treesph.diagnostics.COLUMNS`) at synchronised times.

Physics plugs in as :class:`ForceModule` objects. The integrator calls
``forces(pos, vel, active, t)``; the simulation sums ``module.accelerations(state, active)``
over the modules, takes the smallest ``module.timestep(...)`` as each particle's wished step
(capped by dt_max) and adds ``module.energy(state)`` to the diagnostics. Self-gravity
(:class:`SelfGravity`, tree or direct summation) is the module there is today; hydro,
external potentials and sinks are added the same way.

Potential energy of self-gravity: W = 0.5 sum_i m_i phi_i, phi_i the specific potential of
particle i without its self-interaction (each pair counted once).
"""

from __future__ import annotations

import json
import logging
import math
import os
import signal
import sys
import threading
import time as _time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from . import gravity as _gravity
from .config import Config, ConfigError, load_config
from .diagnostics import DiagnosticsWriter, bin_summary
from .integrator import BlockLeapfrog
from .particles import Particles
from .timestep import gravity_timestep

__all__ = ["Simulation", "RunSummary", "RunInterrupted", "ForceModule", "SelfGravity", "State"]

log = logging.getLogger("treesph")

DIAGNOSTICS_FILE = "diagnostics.csv"


# ---------------------------------------------------------------------------------------------
# force modules
# ---------------------------------------------------------------------------------------------

@dataclass
class State:
    """What a force module sees at a force evaluation.

    particles : the run's Particles (``pos`` at ``time`` for every particle);
    vel : every particle's velocity at ``time`` (exact for active particles, predicted for
        the others: GADGET's VelPred);
    time : the current time;
    fields : the evolved scalars (e.g. "entropy") at ``time``, predicted for particles
        mid-step, or None.
    comoving, a, hubble : in a comoving run (docs/cosmology.md) True, the scale factor and
        H(a); ``time`` is then ln a, positions comoving and ``vel`` the canonical momentum
        p = a^2 dx/dt; a module returns comoving accelerations g such that dp = g int dt/a,
        and timesteps in ln a.
    """

    particles: Particles
    vel: np.ndarray
    time: float
    fields: dict | None = None
    comoving: bool = False
    a: float = 1.0
    hubble: float = 0.0

    @property
    def pos(self) -> np.ndarray:
        return self.particles.pos


class ForceModule:
    """Interface of a piece of physics that gives accelerations.

    Subclasses implement :meth:`accelerations`; :meth:`timestep`, :meth:`energy` and
    :meth:`setup` are optional. ``name`` and :meth:`describe` are what the run logs.
    """

    name = "force module"

    #: the run's :class:`treesph.comoving.Clock` in a comoving run (set by the Simulation
    #: before :meth:`setup`), else None; a module that cannot run comoving raises in setup()
    comoving = None

    def setup(self, particles: Particles, *, mode: str) -> None:
        """Called once before the first force evaluation (allocate per-particle state,
        check that the particles suit this module; ``mode`` is "block" or "fixed")."""

    def accelerations(self, state: State, active: np.ndarray) -> tuple:
        """(acc (n_active, 3), specific potential (n_active,)) for particles ``active``;
        a module with :meth:`fields` returns (acc, pot, {field: rate (n_active,)})."""
        raise NotImplementedError

    def fields(self) -> dict[str, np.ndarray]:
        """Scalars (N,) this module evolves with the integrator's kicks (e.g. the entropy)."""
        return {}

    def synchronise(self, state: State) -> None:
        """Bring the particles' derived fields (u, rho, h) up to date before an output."""

    def snapshot_fields(self) -> dict:
        """Extra gas datasets for snapshots ({"Pressure": array (N_gas,)}, ...)."""
        return {}

    limit_steps = None  #: optional limiter hook, see BlockLeapfrog(limiter=...)

    def timestep(self, state: State, acc: np.ndarray, active: np.ndarray):
        """Wished steps (n_active,) for the active particles, given their total accelerations
        ``acc``, or None for no constraint. The run takes the minimum over modules."""
        return None

    def energy(self, state: State) -> dict[str, float]:
        """Energy contributions at a synchronised time: {"potential": ..., "thermal": ...,
        "internal": ...} ("internal": energy held outside the particles, e.g. what sinks
        swallowed; it counts in E_total only)."""
        return {}

    def angular_momentum(self) -> np.ndarray | None:
        """Angular momentum held outside the particles' orbits (sinks' spins), or None."""
        return None

    def snapshot_type_fields(self) -> dict:
        """Extra datasets for particle types other than gas: {ptype: {name: array or
        (array, (l, m, t) dimensions)}}, one row per particle of that type in particle
        order."""
        return {}

    def remove_particles(self, keep: np.ndarray) -> None:
        """Drop the particles where ``keep`` (N_old,) is False from this module's
        per-particle state (sink accretion removes gas). Modules that hold per-particle state
        override this; the default refuses, naming the module."""
        raise NotImplementedError(f"{self.name}: this module cannot run with particles being "
                                  f"removed (sink accretion)")

    def describe(self) -> str:
        return self.name

    # -- checkpoints (docs/restarts.md) --------------------------------------------------------

    #: attribute names :meth:`state_dict` leaves out (derived data that setup() rebuilds)
    state_exclude: tuple[str, ...] = ()

    def state_dict(self) -> dict:
        """The module's run state for a checkpoint: every instance attribute that is a numpy
        array (copied) or a plain value (bool, int, float, str, None), except those named in
        :attr:`state_exclude`. Other objects (trees, an EOS, a reference to the particles)
        are not saved: :meth:`setup` makes them and the module must rebuild what it needs
        lazily (e.g. a tree set to None). A module whose state lies elsewhere overrides this
        and :meth:`load_state_dict`."""
        out = {}
        for key, v in vars(self).items():
            if key in self.state_exclude:
                continue
            if isinstance(v, np.ndarray):
                if not v.dtype.hasobject:
                    out[key] = v.copy()
            elif v is None or isinstance(v, (bool, int, float, str, np.number, np.bool_)):
                out[key] = v.item() if isinstance(v, (np.number, np.bool_)) else v
        return out

    def load_state_dict(self, state: Mapping) -> None:
        """Restore :meth:`state_dict` after :meth:`setup`. An array goes *in place* into the
        array already there when shape and dtype match (the integrator may hold a reference:
        the SPH entropy is also its evolved field), else it replaces it; plain values are set.
        Raises ValueError naming the module and the attribute when the saved state lacks
        something this module has, or holds something it does not (another version)."""
        mine = self.state_dict()
        # None on one side only: an object (a tree) that was built when the state was saved,
        # or is now; it is not state and stays as setup() left it
        missing = sorted(k for k in set(mine) - set(state) if mine[k] is not None)
        extra = sorted(k for k in set(state) - set(mine) if state[k] is not None)
        if missing or extra:
            raise ValueError(f"{self.name}: the checkpoint's module state does not fit this "
                             f"module (missing: {missing or 'none'}; unknown: {extra or 'none'})")
        for key, v in state.items():
            cur = getattr(self, key, None)
            if v is None and key not in mine:
                continue
            if isinstance(v, np.ndarray):
                if isinstance(cur, np.ndarray) and cur.shape == v.shape and \
                        cur.dtype == v.dtype and cur.flags.writeable:
                    cur[...] = v
                else:
                    setattr(self, key, np.array(v))
            else:
                setattr(self, key, v)


class SelfGravity(ForceModule):
    """Newtonian self-gravity of all particles, by the tree or by direct summation.

    Parameters are those of :func:`treesph.gravity.accelerations` (``method="direct"`` uses
    :func:`treesph.gravity.direct`; theta/criterion/alpha/quadrupole/leaf_size then do not
    apply). ``eta`` is the gravity timestep criterion's accuracy, dt = sqrt(2 eta eps / |a|)
    (Springel 2005, eq. 34), with eps each particle's softening and a its total acceleration.

    With ``criterion="relative"`` each particle's previous gravitational acceleration is kept
    and handed to the walk as ``a_old`` (GADGET-2's OldAcc); the first evaluation uses the
    geometric criterion, as GADGET-2 does.
    """

    name = "self-gravity"
    state_exclude = ("_src", "_src_n")
    #: one tree per step: reuse the tree the SPH module builds over every particle (the
    #: Simulation decides)
    share_tree = True

    def __init__(self, *, method: str = "tree", G: float = 1.0, theta: float = 0.5,
                 criterion: str = "geometric", alpha: float = 0.005, quadrupole: bool = True,
                 kernel: str = "spline", leaf_size: int = _gravity.DEFAULT_LEAF_SIZE,
                 eta: float = 0.025, box: float | None = None, periodic_method: str = "treepm",
                 pm_grid: int | None = None, asmth: float = 1.25, rcut: float = 4.5,
                 adaptive_softening: bool = False):
        if method not in ("tree", "direct"):
            raise ValueError(f"SelfGravity: method must be 'tree' or 'direct', got {method!r}")
        if kernel not in ("spline", "plummer"):
            raise ValueError(f"SelfGravity: kernel must be 'spline' or 'plummer', got {kernel!r}")
        if criterion not in ("geometric", "relative"):
            raise ValueError(f"SelfGravity: criterion must be 'geometric' or 'relative', "
                             f"got {criterion!r}")
        for name, val in (("G", G), ("theta", theta), ("alpha", alpha), ("eta", eta)):
            if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
                raise ValueError(f"SelfGravity: {name} must be a finite number > 0, got {val!r}")
        self.method = method
        self.G = float(G)
        self.theta = float(theta)
        self.criterion = criterion
        self.alpha = float(alpha)
        self.quadrupole = bool(quadrupole)
        self.kernel = kernel
        self.leaf_size = int(leaf_size)
        self.eta = float(eta)
        if box is not None and not (math.isfinite(box) and box > 0):
            raise ValueError(f"SelfGravity: box must be a finite side length > 0, got {box!r}")
        if periodic_method not in ("treepm", "tree_ewald", "ewald"):
            raise ValueError(f"SelfGravity: periodic_method must be 'treepm', 'tree_ewald' or "
                             f"'ewald', got {periodic_method!r}")
        self.box = None if box is None else float(box)
        if self.box is not None and (kernel != "spline" or criterion != "geometric"
                                     or method != "tree"):
            raise ValueError(f"gravity: periodic gravity (gravity.box) uses the spline kernel "
                             f"and the geometric criterion (gravity.method = 'tree' with "
                             f"periodic_method = 'treepm' or 'ewald'); got kernel = {kernel!r}, "
                             f"criterion = {criterion!r}, method = {method!r}")
        self.periodic_method = periodic_method
        self.adaptive_softening = bool(adaptive_softening)
        if self.adaptive_softening and (self.box is not None or kernel != "spline"):
            raise ValueError("gravity.adaptive_softening: needs the spline kernel and open "
                             "boundaries (no gravity.box)")
        #: the SPH module whose h sets the gas softening (adaptive softening; the Simulation
        #: links it and puts SPH first, so that h is current when the tree is walked)
        self.sph = None
        #: the SPH module whose tree (over every particle) this walk reuses: one tree per
        #: step (set by the Simulation, which puts SPH first)
        self.sph_tree = None
        self.pm_grid = None if pm_grid is None else int(pm_grid)
        self.asmth = float(asmth)
        self.rcut = float(rcut)
        self._acc = None
        self._pot = None
        self._have_old = False
        #: particle types the tree leaves out (set to (5,) when a Sinks module gives the
        #: sinks' pairs by direct summation)
        self.exclude_types: tuple[int, ...] = ()
        self._src = None  # indices of the particles in the tree (None: all)

    def _sources(self, p: Particles):
        if not self.exclude_types:
            return None
        if self._src is None or self._src_n != p.n:
            self._src = np.flatnonzero(~np.isin(p.ptype, self.exclude_types))
            self._src_n = p.n
        return self._src

    def remove_particles(self, keep: np.ndarray) -> None:
        self._acc = np.ascontiguousarray(self._acc[keep])
        self._pot = np.ascontiguousarray(self._pot[keep])
        self._src = None

    def tree_supports(self, p: Particles, h_gas=None) -> np.ndarray:
        """Softening supports of every particle as this module's walk uses them (for the tree
        the SPH module builds and this module reuses); ``h_gas``: the gas h when the gas
        softening follows it (adaptive softening), else the particles' fixed softening."""
        from ._softening import SPLINE_SUPPORT_PER_EPS

        eps = p.softening.copy()
        if self.adaptive_softening:
            eps[self.sph_tree.gas] = h_gas / SPLINE_SUPPORT_PER_EPS  # what _adapt writes
        return _gravity._support(eps, self.kernel)

    def _shared_tree(self, state: State):
        """The SPH module's tree over every particle of this evaluation, when it serves this
        walk too."""
        sph = self.sph_tree
        if sph is None or sph._tree is None or sph._tlast_eval != state.time:
            return None
        return sph._tree.shared

    def _adapt(self, p: Particles) -> None:
        """Gas softening at h (Price & Monaghan 2007): eps = h / 2.8, the spline support h."""
        from ._softening import SPLINE_SUPPORT_PER_EPS

        sph = self.sph
        p.softening[sph.gas] = sph.h_now / SPLINE_SUPPORT_PER_EPS

    def setup(self, particles: Particles, *, mode: str) -> None:
        if self.adaptive_softening:
            if self.sph is None:
                raise ValueError("gravity.adaptive_softening: needs hydro (the gas softening "
                                 "follows the SPH h)")
            if self.comoving is not None:
                raise ValueError("gravity.adaptive_softening is not available in comoving "
                                 "runs")
            self._adapt(particles)
        src = self._sources(particles)
        if src is not None and self.box is not None:
            raise ValueError("gravity: sink particles with periodic gravity (gravity.box) are "
                             "not available")
        eps = particles.softening if src is None else particles.softening[src]
        if mode == "block" and np.any(eps <= 0):
            i = int(np.argmax(eps <= 0))
            if src is not None:
                i = int(src[i])
            eps = particles.softening
            raise ValueError(
                f"gravity.softening: particle index {i} (id {int(particles.ids[i])}) has "
                f"softening {eps[i]!r}; block timesteps use dt = sqrt(2 eta eps / |a|) and "
                f"need softening > 0 (or use timestepping.mode = \"fixed\")")
        n = particles.n
        self._acc = np.zeros((n, 3))
        self._pot = np.zeros(n)
        self._have_old = False

    def _periodic(self, p, active, every):
        """TreePM or Ewald forces on the active particles in the periodic cube."""
        from .periodic import periodic_accelerations

        L = self.box
        np.mod(p.pos, L, out=p.pos)
        p.pos[p.pos >= L] = 0.0  # mod can round up to L
        return periodic_accelerations(
            p.pos, p.mass, p.softening, L, G=self.G, method=self.periodic_method,
            theta=self.theta, pm_grid=self.pm_grid, asmth=self.asmth, rcut=self.rcut,
            leaf_size=self.leaf_size, active=None if every else active)

    def accelerations(self, state: State, active: np.ndarray):
        p = state.particles
        if self.adaptive_softening:
            self._adapt(p)
        src = self._sources(p)
        if src is None:
            return self._tree_forces(p, p.pos, p.mass, p.softening, active, active, p.n,
                                     tree=self._shared_tree(state))
        # the tree over the sources only; the excluded particles (sinks) get nothing here
        local = np.full(p.n, -1, np.int64)
        local[src] = np.arange(src.shape[0])
        la = local[active]
        mine = la >= 0
        acc = np.zeros((active.shape[0], 3))
        pot = np.zeros(active.shape[0])
        if mine.any():
            acc[mine], pot[mine] = self._tree_forces(
                None, np.ascontiguousarray(p.pos[src]), p.mass[src], p.softening[src],
                la[mine], active[mine], src.shape[0])
        self._acc[active[~mine]] = 0.0
        self._pot[active[~mine]] = 0.0
        return acc, pot

    def _tree_forces(self, p, pos, mass, soft, idx, gidx, n, tree=None):
        """Forces on the particles ``idx`` of (pos, mass, soft) (n of them) from all of them;
        ``gidx`` are their indices in the run's arrays (for the stored accelerations)."""
        every = idx.shape[0] == n
        subset = None if every else idx
        if self.box is not None:
            acc, pot = self._periodic(p, idx, every)
        elif self.method == "direct":
            acc, pot = _gravity.direct(pos, mass, soft, G=self.G, kernel=self.kernel,
                                       active=subset, pair_softening=self._pair)
        else:
            a_old = None
            if self.criterion == "relative" and self._have_old:
                a_old = self._acc[gidx]
            acc, pot = _gravity.accelerations(
                pos, mass, soft, G=self.G, theta=self.theta,
                criterion=self.criterion, alpha=self.alpha, quadrupole=self.quadrupole,
                kernel=self.kernel, a_old=a_old, leaf_size=self.leaf_size, active=subset,
                pair_softening=self._pair, tree=tree)
        self._acc[gidx] = acc
        self._pot[gidx] = pot
        if every:
            self._have_old = True
        return acc, pot

    def timestep(self, state: State, acc: np.ndarray, active: np.ndarray):
        p = state.particles
        if self.exclude_types:
            # the excluded particles' steps are their own module's (sinks)
            out = np.full(active.shape[0], np.inf)
            mine = ~np.isin(p.ptype[active], self.exclude_types)
            out[mine] = gravity_timestep(acc[mine], p.softening[active[mine]], self.eta)
            return out
        dt = gravity_timestep(acc, p.softening[active], self.eta)
        if state.comoving:
            # GADGET-2 (timestep.c): dt = sqrt(2 eta a eps / |a^-2 g|) in cosmic time, with
            # eps comoving and g the comoving acceleration; in ln a: times H(a)
            dt = dt * (state.hubble * state.a ** 1.5)
        return dt

    @property
    def _pair(self) -> str:
        return "mean" if self.adaptive_softening else "max"

    def energy(self, state: State) -> dict[str, float]:
        # comoving: the peculiar potential energy is 0.5 sum m phi_comoving / a
        w = 0.5 * float(np.dot(state.particles.mass, self._pot)) / state.a
        if self.adaptive_softening:
            from .hydro.gravsoft import softening_self_energy

            # the i = j terms of the mean-rule potential (Price & Monaghan 2007): with them
            # K + U + W is what the correction force conserves
            g = self.sph.gas
            w += softening_self_energy(state.particles.mass[g], self.sph.h_now, self.G)
        return {"potential": w}

    def describe(self) -> str:
        soft = f"{self.kernel} softening"
        if self.box is not None:
            how = {"treepm": "TreePM", "tree_ewald": "tree with the Ewald correction",
                   "ewald": "direct summation with the Ewald correction"}[self.periodic_method]
            mesh = (f", mesh {self.pm_grid if self.pm_grid else 'auto'}^3, ASMTH = "
                    f"{self.asmth:g}, RCUT = {self.rcut:g}, theta = {self.theta:g}"
                    if self.periodic_method == "treepm" else "")
            return (f"self-gravity: periodic cube L = {self.box:g}, {how}{mesh}, {soft}, "
                    f"G = {self.G:.6g}")
        if self.method == "direct":
            return f"self-gravity: direct summation, {soft}, G = {self.G:.6g}"
        crit = (f"theta = {self.theta:g}" if self.criterion == "geometric" else
                f"relative criterion alpha = {self.alpha:g} (geometric theta = {self.theta:g} "
                f"on the first step)")
        quad = "monopole + quadrupole" if self.quadrupole else "monopole only"
        if self.adaptive_softening:
            soft = ("gas softening at h (Price & Monaghan 2007: mean pair rule, correction "
                    "terms), others spline")
        return (f"self-gravity: tree ({crit}, {quad}, leaves of <= {self.leaf_size}), {soft}, "
                f"G = {self.G:.6g}")


# ---------------------------------------------------------------------------------------------
# the run
# ---------------------------------------------------------------------------------------------

@dataclass
class RunSummary:
    """What :meth:`Simulation.run` did."""

    steps: int  #: integrator steps
    force_evals: int  #: particle force evaluations (initial ones included)
    wall_s: float  #: wall-clock seconds of run() (first forces included)
    energy_error: float  #: (E(t_end) - E(t_begin)) / |E(t_begin)|
    max_energy_error: float  #: max |dE/E| over the diagnostics rows
    t_end: float
    n_particles: int
    snapshots: list = field(default_factory=list)  #: paths written
    diagnostics: str | None = None  #: path of diagnostics.csv, if written

    @property
    def updates_per_s(self) -> float:
        """Particle force evaluations per wall-clock second."""
        return self.force_evals / self.wall_s if self.wall_s > 0 else float("nan")


class RunInterrupted(Exception):
    """:meth:`Simulation.run` stopped early at a synchronised time, on SIGTERM/SIGINT or
    :meth:`Simulation.request_stop`, after writing a checkpoint (docs/restarts.md).

    Attributes: ``reason`` ("SIGTERM", "SIGINT", or the request's text), ``checkpoint`` (the
    file written, a Path, or None without an output folder), ``time`` (where it stopped),
    ``output_dir`` (to resume: ``treesph run --restart output_dir``).
    """

    def __init__(self, reason: str, checkpoint, time: float, output_dir):
        self.reason = reason
        self.checkpoint = checkpoint
        self.time = time
        self.output_dir = output_dir
        where = f"; checkpoint {checkpoint}" if checkpoint is not None else " (no checkpoint)"
        super().__init__(f"run stopped by {reason} at t = {time:.10g}{where}")


def _finite(name: str, x, *, positive: bool = False) -> float:
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, float, np.number)):
        raise ValueError(f"Simulation: {name} must be a number, got {x!r}")
    v = float(x)
    if not math.isfinite(v) or (positive and v <= 0):
        raise ValueError(f"Simulation: {name} must be finite{' and > 0' if positive else ''}, "
                         f"got {x!r}")
    return v


class Simulation:
    """Particles, force modules and run settings; :meth:`run` integrates to ``t_end``.

    Parameters
    ----------
    particles : Particles (advanced in place).
    modules : ForceModule objects; none means free drift.
    t_end, t_begin : the run's interval.
    dt_max, eta, max_bins, dt_min, mode, dt_fixed : the integrator's settings (see
        :class:`treesph.integrator.BlockLeapfrog`); ``eta`` is used by modules built here
        (from_config) and is recorded only.
    output_dir : folder for snapshots and diagnostics.csv (created); None writes nothing
        (diagnostics rows are still kept in :attr:`diagnostics`).
    output_times : snapshot times, increasing, within [t_begin, t_end].
    snapshot_base : snapshot file stem (GADGET's SnapshotFileBase).
    diagnostics_every : a diagnostics row at a synchronised time only when at least this
        many steps passed since the last one (rows at output times and at t_end always).
    units : a UnitSystem (or None: dimensionless) for the snapshots.
    parameters : the resolved parameters echoed into every snapshot.
    name : the run's name (logged).
    checkpoint_interval_s : restart files in ``output_dir/restart/`` (docs/restarts.md):
        None (default) writes none; 0 writes one only when SIGTERM/SIGINT or
        :meth:`request_stop` stops the run; > 0 also every that many wall-clock seconds
        and at the end. Checkpoints are taken at synchronised times only.
    cosmology : a :class:`treesph.cosmology.Cosmology` for a comoving run (docs/cosmology.md):
        t_begin, t_end and output_times are then scale factors a, dt_max (and dt_fixed,
        dt_min) steps in ln a; ``particles.vel`` holds the canonical momentum p = a^2 dx/dt
        during the run (build with :func:`treesph.cosmology.canonical_from_gadget`), snapshots
        store GADGET's u = p / a^(3/2).
    """

    def __init__(self, particles: Particles, modules: Sequence[ForceModule] = (), *,
                 t_end: float, dt_max: float, t_begin: float = 0.0, mode: str = "block",
                 dt_fixed: float | None = None, eta: float = 0.025, max_bins: int = 30,
                 dt_min: float | None = None, output_dir=None,
                 output_times: Sequence[float] = (), snapshot_base: str = "snapshot",
                 diagnostics_every: int = 1, units=None, parameters: Mapping | None = None,
                 name: str = "run", checkpoint_interval_s: float | None = None,
                 cosmology=None):
        if not isinstance(particles, Particles):
            raise ValueError(f"Simulation: particles must be a Particles, got {type(particles)}")
        self.particles = particles
        self.modules = list(modules)
        for m in self.modules:
            if not isinstance(m, ForceModule):
                raise ValueError(f"Simulation: modules must be ForceModule objects, got {m!r}")
        self.t_begin = _finite("t_begin", t_begin)
        self.t_end = _finite("t_end", t_end)
        if not self.t_end > self.t_begin:
            raise ValueError(f"Simulation: t_end = {t_end!r} must be > t_begin = {t_begin!r}")
        if mode not in ("block", "fixed"):
            raise ValueError(f"Simulation: mode must be 'block' or 'fixed', got {mode!r}")
        self.mode = mode
        self.dt_max = _finite("dt_max", dt_max, positive=True)
        self.dt_fixed = None if dt_fixed is None else _finite("dt_fixed", dt_fixed, positive=True)
        if mode == "fixed" and self.dt_fixed is None:
            raise ValueError("Simulation: mode 'fixed' needs dt_fixed")
        self.eta = _finite("eta", eta, positive=True)
        self.max_bins = int(max_bins)
        self.dt_min = dt_min
        times = [_finite("output_times", t) for t in output_times]
        if any(b <= a for a, b in zip(times, times[1:])):
            raise ValueError(f"Simulation: output_times must be strictly increasing, got {times}")
        outside = [t for t in times if not self.t_begin <= t <= self.t_end]
        if outside:
            raise ValueError(f"Simulation: output times {outside} lie outside [t_begin, t_end] = "
                             f"[{self.t_begin!r}, {self.t_end!r}]")
        self.output_times = times
        self.cosmology = cosmology
        self.clock = None
        if cosmology is not None:
            from .comoving import Clock

            if not self.t_begin > 0:
                raise ValueError(f"Simulation: a comoving run's t_begin is the initial scale "
                                 f"factor and must be > 0, got {t_begin!r}")
            self.clock = Clock(cosmology, self.t_begin, self.t_end)
            for m in self.modules:
                m.comoving = self.clock
        if not isinstance(snapshot_base, str) or not snapshot_base or "/" in snapshot_base:
            raise ValueError(f"Simulation: snapshot_base must be a file stem, got "
                             f"{snapshot_base!r}")
        self.snapshot_base = snapshot_base
        if int(diagnostics_every) < 1:
            raise ValueError(f"Simulation: diagnostics_every must be >= 1, got {diagnostics_every}")
        self.diagnostics_every = int(diagnostics_every)
        self.output_dir = None if output_dir is None else Path(os.fspath(output_dir))
        self.units = units
        self.parameters = dict(parameters) if parameters is not None else None
        self.name = name
        self.diagnostics: list[dict] = []  #: the rows of diagnostics.csv, in memory
        self.integrator: BlockLeapfrog | None = None
        self.box_size = 0.0  #: periodic box side for snapshot headers (0: open)
        self._ran = False
        self._setup_done = False
        if checkpoint_interval_s is not None:
            checkpoint_interval_s = _finite("checkpoint_interval_s", checkpoint_interval_s)
            if checkpoint_interval_s < 0:
                raise ValueError(f"Simulation: checkpoint_interval_s must be >= 0 (0: only on "
                                 f"a signal), got {checkpoint_interval_s!r}")
        self.checkpoint_interval_s = checkpoint_interval_s
        self._sinks = self._wire_sinks()
        self._wire_adaptive_softening()
        self._wire_shared_tree()
        self._restored: dict | None = None  # a checkpoint to continue from (load_checkpoint)
        self._stop_reason: str | None = None  # set by a signal or request_stop()
        self._callbacks: list = []

    def _wire_sinks(self):
        """With a sinks module: the tree leaves the sinks out, and the sinks' energy
        bookkeeping learns of the other modules (treesph.sinks)."""
        sinks = [m for m in self.modules if hasattr(m, "accrete") and hasattr(m, "sink_index")]
        if not sinks:
            return None
        if len(sinks) > 1:
            raise ValueError("Simulation: more than one sinks module")
        sk = sinks[0]
        if self.cosmology is not None:
            raise ValueError("Simulation: sink particles are not available in comoving runs")
        ext = []
        for m in self.modules:
            if isinstance(m, SelfGravity):
                m.exclude_types = (5,)
                m._src = None
                sk.pair_gravity = (m.G, m.kernel)
            elif hasattr(m, "potential") and hasattr(m, "evaluate"):
                ext.append(m)
            elif hasattr(m, "internal_energy"):
                sk.thermal_energy = m.internal_energy
                sk.removal_energy = m.removal_energy
        if ext:
            sk.external_potential = lambda x: sum(m.potential(x) for m in ext)
        return sk

    def _wire_shared_tree(self) -> None:
        """One tree per step for both walks (DESIGN.md; GADGET-2's one tree): when the SPH
        module comes before a tree self-gravity on open boundaries and nothing is left out of
        the gravity tree, the SPH module builds the tree over every particle with the
        softening supports and the gravity walk reuses it (the same tree it would build:
        identical gravity). Every particle gas: that tree is the SPH tree itself; gas with
        collisionless particles: the SPH walks use its gas-holding nodes
        (:meth:`treesph.hydro.sph.GasTree.within`)."""
        sgs = [m for m in self.modules if isinstance(m, SelfGravity)]
        sphs = [m for m in self.modules if hasattr(m, "adaptive_G")]
        if len(sgs) != 1 or len(sphs) != 1:
            return
        sg, sph = sgs[0], sphs[0]
        if not (sg.share_tree and sg.method == "tree" and sg.box is None and
                not sg.exclude_types and self.modules.index(sph) < self.modules.index(sg)
                and not np.any(sph.box > 0)):
            return
        sg.sph_tree = sph
        sph.share_tree = sg

    def _wire_adaptive_softening(self) -> None:
        """Adaptive gas softening (gravity.adaptive_softening): the SPH module must come
        before self-gravity and hands it h; it adds the correction force."""
        for k, m in enumerate(self.modules):
            if isinstance(m, SelfGravity) and m.adaptive_softening:
                sph = [j for j, s in enumerate(self.modules) if hasattr(s, "adaptive_G")]
                if not sph or sph[0] > k:
                    raise ValueError("Simulation: adaptive softening needs the SPH module "
                                     "before self-gravity in the module list")
                m.sph = self.modules[sph[0]]
                m.sph.adaptive_G = m.G

    def _accrete(self, integ: BlockLeapfrog, opened: np.ndarray) -> None:
        """Sink accretion as particles open their steps (treesph.sinks): merge, then drop
        the accreted particles from the particles, every module and the integrator."""
        sk = self._sinks
        removed = sk.accrete(self.particles, opened, integ._acc, integ._pot)
        if removed.shape[0] == 0:
            return
        keep = np.ones(self.particles.n, np.bool_)
        keep[removed] = False
        for m in self.modules:
            m.remove_particles(keep)
        self.particles.remove(keep)
        integ.remove_particles(keep, fields=self._fields())
        log.debug("sinks: %d particle(s) accreted at t = %.10g", removed.shape[0], integ.time)

    # ------------------------------------------------------------------ from a parameter file

    @classmethod
    def from_config(cls, cfg, output_dir=None, *, _particles=None) -> "Simulation":
        """Build a run from a :class:`treesph.config.Config` (or a path / mapping for
        :func:`treesph.config.load_config`). ``output_dir`` overrides ``output.dir``.

        Raises ConfigError (a ValueError) naming the parameter for anything the schema alone
        cannot check (IC generator parameters, softening 0 with block steps, threads).
        (``_particles``: use these instead of the ICs; :meth:`from_checkpoint` does.)
        """
        if not isinstance(cfg, Config):
            cfg = load_config(cfg)
        where = str(cfg.source) if cfg.source is not None else "config"
        _set_threads(cfg.run.threads, where)
        particles = _particles if _particles is not None else _make_particles(cfg, where)
        ts = cfg.timestepping
        modules: list[ForceModule] = []
        g = cfg.gravity
        hy = cfg.hydro
        cosmology = _make_cosmology(cfg, where)
        if cosmology is not None and _particles is None:
            from .cosmology import canonical_from_gadget

            # GADGET's ICs hold u = v_pec / sqrt(a); the run evolves p = a^2 dx/dt
            particles.vel[...] = canonical_from_gadget(particles.vel, ts.t_begin)
        gbox = g.box
        if gbox is None and hy.enabled and hy.box is not None and g.enabled:
            sides = [float(b) for b in hy.box]
            if len(set(sides)) != 1 or sides[0] <= 0:
                raise ConfigError(f"{where}: hydro.box = {hy.box} with self-gravity: periodic "
                                  "gravity needs a cubic box (three equal sides)",
                                  key="hydro.box")
            gbox = sides[0]
        elif gbox is not None and hy.enabled and hy.box is not None and \
                any(float(b) != gbox for b in hy.box):
            raise ConfigError(f"{where}: gravity.box = {gbox!r} differs from hydro.box = "
                              f"{hy.box}", key="gravity.box")
        if g.enabled and g.adaptive_softening and (g.kernel != "spline" or gbox is not None):
            raise ConfigError(f"{where}: gravity.adaptive_softening needs gravity.kernel = "
                              f"'spline' and open boundaries (got kernel = {g.kernel!r}, box = "
                              f"{gbox!r})", key="gravity.adaptive_softening")
        if g.enabled and g.adaptive_softening and not hy.enabled:
            raise ConfigError(f"{where}: gravity.adaptive_softening needs hydro.enabled = true "
                              "(the gas softening follows the SPH h)",
                              key="gravity.adaptive_softening")
        if g.enabled:
            if g.softening_by_type is not None:
                eps = np.asarray(g.softening_by_type, dtype=np.float64)[particles.ptype]
                what = "gravity.softening_by_type"
            else:
                eps = np.full(particles.n, g.softening)
                what = f"gravity.softening = {g.softening:g}"
            given = particles.softening
            if np.any(given > 0) and not np.allclose(given, eps, rtol=1e-12, atol=0):
                log.warning("%s replaces the initial conditions' softening (%g..%g)", what,
                            float(given.min()), float(given.max()))
            particles.softening[:] = eps
            modules.append(SelfGravity(method=g.method, G=cfg.units.G, theta=g.theta,
                                       criterion=g.criterion, alpha=g.alpha,
                                       quadrupole=g.quadrupole, kernel=g.kernel,
                                       leaf_size=g.leaf_size, eta=ts.eta, box=gbox,
                                       periodic_method=g.periodic_method, pm_grid=g.pm_grid,
                                       asmth=g.asmth, rcut=g.rcut,
                                       adaptive_softening=g.adaptive_softening))
        box_size = 0.0 if gbox is None or not g.enabled else float(gbox)
        if hy.enabled:
            sph = _make_sph(cfg, particles, where)
            share = (g.enabled and g.method == "tree" and gbox is None and hy.box is None
                     and not cfg.sinks.enabled)
            if g.enabled and (g.adaptive_softening or share):
                # SPH first: its density sets h before the tree is walked with it, and its
                # tree (over every particle) serves the gravity walk too
                modules.insert(0, sph)
            else:
                modules.append(sph)
            if hy.box is not None:
                box_size = float(max(hy.box))
        from .external import from_config as _external_from_config  # it imports this module

        ext = _external_from_config(cfg, where)
        sk = cfg.sinks
        if sk.enabled:
            if cosmology is not None:
                raise ConfigError(f"{where}: sink particles are not available in comoving runs "
                                  "(cosmology.enabled = true)", key="sinks.enabled")
            if g.enabled and gbox is not None:
                raise ConfigError(f"{where}: sink particles are not available with periodic "
                                  "gravity (gravity.box)", key="sinks.enabled")
            from .sinks import Sinks

            modules.append(Sinks(accretion_radius=sk.accretion_radius, softening=sk.softening,
                                 G=cfg.units.G, eta=sk.eta, check_bound=sk.check_bound,
                                 accrete=sk.accrete))
        if ext is not None:
            if cosmology is not None:
                raise ConfigError(f"{where}: external potentials are not available in comoving "
                                  "runs (cosmology.enabled = true)", key="external.type")
            modules.append(ext)
        out = cfg.output
        sim = cls(particles, modules, t_end=ts.t_end, t_begin=ts.t_begin, dt_max=ts.dt_max,
                  mode=ts.mode, dt_fixed=ts.dt_fixed, eta=ts.eta, max_bins=ts.max_bins,
                  dt_min=ts.dt_min, output_dir=output_dir if output_dir is not None else out.dir,
                  output_times=out.times, snapshot_base=out.snapshot_base,
                  diagnostics_every=out.diagnostics_every, units=cfg.units,
                  parameters=cfg.to_dict(), name=cfg.run.name,
                  checkpoint_interval_s=out.checkpoint_interval_s, cosmology=cosmology)
        sim.box_size = box_size
        try:
            for m in modules:
                m.setup(particles, mode=ts.mode)
        except ValueError as exc:
            head = str(exc).split(":", 1)[0]
            key = head if head.startswith(("gravity.", "hydro.", "sinks.")) else None
            raise ConfigError(f"{where}: {exc}", key=key) from None
        sim._setup_done = True
        return sim

    # ------------------------------------------------------------------ running

    def snapshot_path(self, k: int) -> Path:
        """Path of the k-th snapshot (GADGET's BASE_NNN.hdf5)."""
        if self.output_dir is None:
            raise ValueError("Simulation: no output_dir set")
        return self.output_dir / f"{self.snapshot_base}_{k:03d}.hdf5"

    def describe(self) -> list[str]:
        """One line per part of the run that is switched on (what run() logs)."""
        p = self.particles
        counts = np.bincount(p.ptype.astype(np.int64), minlength=6)
        kinds = ", ".join(f"{c} of type {t}" for t, c in enumerate(counts) if c)
        lines = [f"run {self.name!r}: {p.n} particles ({kinds}), t = {self.t_begin:g} .. "
                 f"{self.t_end:g}"]
        if self.modules:
            lines += [m.describe() for m in self.modules]
        else:
            lines.append("no force modules: particles drift freely")
        if self.mode == "block":
            lines.append(f"timesteps: block (power-of-two bins), dt_max = {self.dt_max:g}, "
                         f"max_bins = {self.max_bins}, eta = {self.eta:g}")
        else:
            lines.append(f"timesteps: fixed, dt = {self.dt_fixed:g}")
        if self.output_dir is not None:
            lines.append(f"output: {len(self.output_times)} snapshot(s) and {DIAGNOSTICS_FILE} "
                         f"in {self.output_dir}")
        else:
            lines.append("output: none (no output_dir)")
        every = self.checkpoint_interval_s
        if every is not None and self.output_dir is not None:
            when = (f"every {every:g} s of wall-clock time, at the end and " if every > 0
                    else "")
            lines.append(f"checkpoints: {when}on SIGTERM/SIGINT, in "
                         f"{self.output_dir / 'restart'}")
        return lines

    def _T(self, t: float) -> float:
        """The integrator's timeline value of a user time (ln a in a comoving run)."""
        return math.log(t) if self.clock is not None else t

    def _label(self, T: float) -> float:
        """The user time (scale factor in a comoving run) of a timeline value."""
        return math.exp(T) if self.clock is not None else T

    def _mkstate(self, vel, T, fields=None) -> State:
        if self.clock is None:
            return State(self.particles, vel, T, fields)
        return State(self.particles, vel, T, fields, comoving=True, a=math.exp(T),
                     hubble=self.clock.hubble(T))

    def _forces(self, pos, vel, active, t, fields=None):
        state = self._mkstate(vel, t, fields)
        na = active.shape[0]
        acc = np.zeros((na, 3))
        pot = np.zeros(na)
        rates: dict[str, np.ndarray] = {}
        for m in self.modules:
            out = m.accelerations(state, active)
            acc += out[0]
            pot += out[1]
            if len(out) > 2:
                rates.update(out[2])
        if fields is None:
            return acc, pot
        return acc, pot, rates

    def _fields(self) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        for m in self.modules:
            for name, arr in m.fields().items():
                if name in out:
                    raise ValueError(f"Simulation: two modules evolve the field {name!r}")
                out[name] = arr
        return out

    def _limiter(self):
        hooks = [m.limit_steps for m in self.modules if m.limit_steps is not None]
        if not hooks:
            return None

        def limit(idx, want, steps):
            lim = hooks[0](idx, want, steps)
            for h in hooks[1:]:
                lim = np.minimum(lim, h(idx, want, steps))
            return lim
        return limit

    def _synchronise(self, integ: BlockLeapfrog) -> None:
        state = self._mkstate(self.particles.vel, integ.time)
        for m in self.modules:
            m.synchronise(state)

    def _timestep(self, pos, vel, acc, active, t):
        state = self._mkstate(vel, t)
        dt = np.full(active.shape[0], np.inf)
        for m in self.modules:
            d = m.timestep(state, acc, active)
            if d is not None:
                np.minimum(dt, d, out=dt)
        return dt

    def _row(self, integ: BlockLeapfrog, t_wall0: float) -> dict:
        p = self.particles
        self._synchronise(integ)
        state = self._mkstate(p.vel, integ.time)
        # comoving: the peculiar kinetic energy, v_pec = p / a
        ekin = p.kinetic_energy() / state.a ** 2
        gas = p.ptype == 0
        etherm = float(np.dot(p.mass[gas], p.u[gas]))
        epot = 0.0
        einternal = 0.0
        for m in self.modules:
            contrib = m.energy(state)
            epot += float(contrib.get("potential", 0.0))
            etherm += float(contrib.get("thermal", 0.0))
            einternal += float(contrib.get("internal", 0.0))
        etot = ekin + etherm + epot + einternal
        if self.clock is not None:
            etot += self._layzer_irvine(integ.time, ekin, etherm, epot)
        mom = p.momentum()
        ang = p.angular_momentum()
        for m in self.modules:
            spin = m.angular_momentum()
            if spin is not None:
                ang = ang + spin
        bmin, bmax, nb = bin_summary(integ.bin_histogram())
        return {
            "time": self._label(integ.time), "step": integ.n_steps,
            "n_active": int(integ.active.shape[0]),
            "E_kinetic": ekin, "E_thermal": etherm, "E_potential": epot, "E_total": etot,
            "dE_rel": float("nan"),
            "p_x": mom[0], "p_y": mom[1], "p_z": mom[2],
            "L_x": ang[0], "L_y": ang[1], "L_z": ang[2],
            "bin_min": bmin, "bin_max": bmax, "n_bins": nb,
            "wall_s": _time.perf_counter() - t_wall0, "force_evals": integ.n_force_evals,
        }

    def _layzer_irvine(self, T: float, ekin: float, etherm: float, epot: float) -> float:
        """The cosmic energy equation's integral (Layzer 1963; Irvine 1961), accumulated over
        the diagnostics rows by the trapezoid rule in T = ln a:

            d(K + U + W)/dt = -H (2 K + W + 3 (gamma - 1) U)   (adiabatic gas, no shocks),

        so E_total = K + U + W + int (2 K + W + 3 (gamma - 1) U) dln a stays constant up to
        the integration error and the viscous heating's share (shocks add entropy: after a
        caustic the sum drifts by the heat they make). K, U, W peculiar and physical."""
        gamma = next((m.eos.gamma for m in self.modules if hasattr(m, "eos")), 5.0 / 3.0)
        f = 2.0 * ekin + epot + 3.0 * (gamma - 1.0) * etherm
        lp = self._lp
        if lp.li_prev is not None:
            T0, f0 = lp.li_prev
            if T > T0:
                lp.li_sum += 0.5 * (f0 + f) * (T - T0)
        if lp.li_prev is None or T > lp.li_prev[0]:
            lp.li_prev = (float(T), float(f))
        return lp.li_sum

    def run(self, *, progress: bool = False) -> RunSummary:
        """Integrate from t_begin to t_end, writing snapshots and diagnostics.

        ``progress``: show a tqdm bar over simulation time on stderr. A Simulation runs once.
        After :meth:`load_checkpoint` (or :meth:`from_checkpoint`) the run continues from the
        checkpoint. With ``checkpoint_interval_s`` set (and an output folder), SIGTERM and
        SIGINT stop the run at the next synchronised time with a checkpoint and raise
        :class:`RunInterrupted` (a second SIGINT interrupts at once).
        """
        if self._ran:
            raise RuntimeError("Simulation.run: this simulation has already run")
        self._ran = True
        for line in self.describe():
            log.info("%s", line)
        if not self._setup_done:
            for m in self.modules:
                m.setup(self.particles, mode=self.mode)
            self._setup_done = True
        restored = self._restored
        lp = restored["loop"] if restored is not None else _Loop()
        self._lp = lp
        if restored is not None:
            self.diagnostics = list(restored["diagnostics"])
        self._preflight(lp)

        t_wall0 = _time.perf_counter() - lp.wall_s  # wall_s counts every session of the run
        self._t_last_checkpoint = _time.perf_counter()
        writer = None
        bar = None

        def emit(row):
            if lp.e0 is None:
                lp.e0 = row["E_total"]
            e0 = lp.e0
            row["dE_rel"] = (row["E_total"] - e0) / abs(e0) if e0 != 0 else float("nan")
            self.diagnostics.append(row)
            if writer is not None:
                writer.write(row)

        def on_step(integ):
            if bar is not None:
                bar.update(integ.time - self._T(self.t_begin) - bar.n)
            for cb in self._callbacks:
                cb(self, integ)
            if not integ.synchronised():
                return
            if integ.n_steps - lp.last_row_step >= self.diagnostics_every:
                if lp.held is not None:
                    emit(lp.held)
                lp.held = self._row(integ, t_wall0)
                lp.last_row_step = integ.n_steps
            self._checkpoint_if_due(integ, lp, t_wall0)

        def at_output(integ, t_exact):
            """A row exactly at an output time (or t_end), all particles synchronised."""
            held = lp.held
            if held is not None and held["step"] == integ.n_steps:
                held["time"] = self._label(t_exact)  # the step that reached t: snapped to t
                held["wall_s"] = _time.perf_counter() - t_wall0
            else:
                if held is not None:
                    emit(held)
                held = self._row(integ, t_wall0)
                held["time"] = self._label(t_exact)
                lp.last_row_step = integ.n_steps
            emit(held)
            lp.held = None

        stepped = False
        with self._stop_on_signals():
            try:
                if self.output_dir is not None:
                    writer = DiagnosticsWriter(self.output_dir / DIAGNOSTICS_FILE)
                    # a resumed run rewrites the rows up to its checkpoint (those of a killed
                    # run past it are dropped) and goes on appending
                    writer.write_rows(self.diagnostics)
                integ = BlockLeapfrog(self.particles, self._forces, dt_max=self.dt_max,
                                      eta=self.eta, max_bins=self.max_bins, dt_min=self.dt_min,
                                      mode=self.mode, dt_fixed=self.dt_fixed,
                                      timestep_fn=self._timestep, t0=self._T(self.t_begin),
                                      clock=self.clock,
                                      fields=self._fields(), limiter=self._limiter(),
                                      restore=None if restored is None else
                                      restored["integrator"])
                self.integrator = integ
                if restored is None:
                    at_output(integ, self._T(self.t_begin))
                else:
                    log.info("resuming at t = %.10g (step %d) from %s", self._label(integ.time),
                             integ.n_steps, restored["file"])
                integ.add_callback(on_step)
                if self._sinks is not None:
                    integ.add_open_hook(self._accrete)
                if progress:
                    from tqdm import tqdm

                    bar = tqdm(total=self._T(self.t_end) - self._T(self.t_begin),
                               unit="ln a" if self.clock is not None else "t", file=sys.stderr,
                               dynamic_ncols=True, desc=self.name, initial=0,
                               bar_format="{desc}: {percentage:3.0f}%|{bar}| t = {n:.4g}/"
                                          "{total:.4g} [{elapsed}<{remaining}]")
                    bar.update(integ.time - self._T(self.t_begin))
                stops = self._stops()
                for i in range(lp.i_stop, len(stops)):
                    lp.i_stop = i
                    t_stop = stops[i]
                    if integ.resume_advance():  # the checkpoint was taken on the way to t_stop
                        stepped = True
                        at_output(integ, integ.time)
                    elif t_stop > integ.time:
                        stepped = True
                        integ.advance_to(t_stop)
                        at_output(integ, integ.time)
                    if lp.k_out < len(self.output_times) and \
                            t_stop == self._T(self.output_times[lp.k_out]):
                        if self.output_dir is not None:
                            lp.snapshots.append(Path(self._write_snapshot(lp.k_out, integ)).name)
                        lp.k_out += 1
                lp.i_stop = len(stops)
                if self.checkpoint_interval_s and self.output_dir is not None and (
                        stepped or restored is None):
                    self._checkpoint(integ, lp, t_wall0, "end")
                if restored is not None and not stepped:
                    log.info("the checkpoint is at the end of the run (t = %.10g): nothing to "
                             "do", integ.time)
            finally:
                if bar is not None:
                    if self.integrator is not None:
                        bar.update(self.integrator.time - self._T(self.t_begin) - bar.n)
                    bar.close()
                if writer is not None:
                    writer.close()

        wall = _time.perf_counter() - t_wall0
        de = np.array([r["dE_rel"] for r in self.diagnostics])
        snapshots = [str(self.output_dir / name) for name in lp.snapshots] \
            if self.output_dir is not None else []
        summary = RunSummary(
            steps=integ.n_steps, force_evals=integ.n_force_evals, wall_s=wall,
            energy_error=float(de[-1]),
            max_energy_error=float(np.nanmax(np.abs(de))) if np.isfinite(de).any() else math.nan,
            t_end=self._label(integ.time), n_particles=self.particles.n, snapshots=snapshots,
            diagnostics=(str(self.output_dir / DIAGNOSTICS_FILE)
                         if self.output_dir is not None else None))
        log.info("done: %d steps, %d force evaluations (%.3g per second), %.3g s wall, "
                 "energy error %.3g (max %.3g)", summary.steps, summary.force_evals,
                 summary.updates_per_s, summary.wall_s, summary.energy_error,
                 summary.max_energy_error)
        return summary

    def _stops(self) -> list[float]:
        """Where run() synchronises: the output times, then t_end."""
        stops = list(self.output_times)
        if not stops or stops[-1] < self.t_end:
            stops.append(self.t_end)
        stops = [self._T(t) for t in stops]
        return stops

    # ------------------------------------------------------------------ checkpoints, stopping

    def add_callback(self, fn) -> None:
        """Run ``fn(simulation, integrator)`` after every integrator step of :meth:`run`
        (live analysis, a custom stop rule calling :meth:`request_stop`). Callbacks are not
        saved in checkpoints: add them again to a resumed run."""
        if not callable(fn):
            raise ValueError(f"Simulation.add_callback: not callable: {fn!r}")
        self._callbacks.append(fn)

    def request_stop(self, reason: str = "request_stop()") -> None:
        """Ask :meth:`run` to stop at the next synchronised time, writing a checkpoint (when
        there is an output folder and checkpoints are on), and raise :class:`RunInterrupted`.
        Safe to call from a signal handler, a callback or another thread."""
        if self._stop_reason is None:
            self._stop_reason = str(reason)

    def checkpoint_path(self) -> Path:
        """``output_dir/restart/checkpoint.hdf5``, the latest checkpoint of this run."""
        from .io.checkpoint import checkpoint_path

        if self.output_dir is None:
            raise ValueError("Simulation: no output_dir set")
        return checkpoint_path(self.output_dir)

    @contextmanager
    def _stop_on_signals(self):
        """SIGTERM/SIGINT call request_stop() while run() runs (main thread, checkpoints on);
        a second SIGINT raises KeyboardInterrupt at once. The old handlers come back after."""
        if self.checkpoint_interval_s is None or self.output_dir is None or \
                threading.current_thread() is not threading.main_thread():
            yield
            return

        def handler(signum, frame):
            name = signal.Signals(signum).name
            if self._stop_reason is not None and signum == signal.SIGINT:
                raise KeyboardInterrupt
            if self._stop_reason is None:
                self._stop_reason = name
                log.warning("%s received: stopping at the next synchronised time (at most "
                            "dt_max = %g of simulation time ahead) with a checkpoint", name,
                            self.dt_max)

        old = {}
        try:
            for sig in (signal.SIGTERM, signal.SIGINT):
                old[sig] = signal.signal(sig, handler)
            yield
        finally:
            for sig, h in old.items():
                # None: a handler installed outside Python, which cannot be put back
                signal.signal(sig, h if h is not None else signal.SIG_DFL)

    def _checkpoint_if_due(self, integ: BlockLeapfrog, lp: "_Loop", t_wall0: float) -> None:
        """At a synchronised step end: checkpoint when stopping or when the interval is up."""
        stop = self._stop_reason
        if stop is not None:
            path = None
            if self.checkpoint_interval_s is not None and self.output_dir is not None:
                path = self._checkpoint(integ, lp, t_wall0, "stop")
                log.warning("stopped by %s at t = %.10g (step %d); checkpoint %s; resume with: "
                            "treesph run --restart %s", stop, self._label(integ.time),
                            integ.n_steps, path, self.output_dir)
            else:
                log.warning("stopped by %s at t = %.10g (step %d); no checkpoint (no output "
                            "folder or checkpoints off)", stop, self._label(integ.time),
                            integ.n_steps)
            raise RunInterrupted(stop, path, self._label(integ.time), self.output_dir)
        every = self.checkpoint_interval_s
        if every and self.output_dir is not None and \
                _time.perf_counter() - self._t_last_checkpoint >= every:
            self._checkpoint(integ, lp, t_wall0, "interval")

    def _checkpoint(self, integ: BlockLeapfrog, lp: "_Loop", t_wall0: float, kind: str) -> Path:
        """Write the run's complete state to output_dir/restart/checkpoint.hdf5."""
        from .io.checkpoint import config_json, write_checkpoint

        t0 = _time.perf_counter()
        lp.wall_s = t0 - t_wall0
        state = self._state(integ, lp)
        meta = {"time": float(integ.time), "step": int(integ.n_steps), "kind": kind,
                "n_particles": int(self.particles.n), "run_name": self.name}
        params = config_json(self.parameters)
        if params is not None:
            meta["parameters"] = params
        path = write_checkpoint(self.checkpoint_path(), state, meta=meta)
        self._t_last_checkpoint = _time.perf_counter()
        log.info("checkpoint %s at t = %.10g (step %d, %s, %.2g s)", path, self._label(integ.time),
                 integ.n_steps, kind, self._t_last_checkpoint - t0)
        return path

    def _settings(self) -> dict:
        """What must be equal for a checkpoint to continue this run."""
        return {
            "t_begin": self.t_begin, "t_end": self.t_end, "dt_max": self.dt_max,
            "mode": self.mode, "dt_fixed": self.dt_fixed, "eta": self.eta,
            "max_bins": self.max_bins,
            "dt_min": None if self.dt_min is None else float(self.dt_min),
            "output_times": np.array(self.output_times, dtype=np.float64),
            "snapshot_base": self.snapshot_base, "diagnostics_every": self.diagnostics_every,
            "n_particles": int(self.particles.n),
            "modules": "; ".join(f"{type(m).__module__}.{type(m).__qualname__}"
                                 for m in self.modules),
        }

    def _state(self, integ: BlockLeapfrog, lp: "_Loop") -> dict:
        p = self.particles
        parts = {k: getattr(p, k) for k in _PARTICLE_ARRAYS}
        parts["extra"] = dict(p.extra)
        rows = self.diagnostics
        cols = list(rows[0]) if rows else []
        diag = {c: np.array([r[c] for r in rows],
                            dtype=np.int64 if isinstance(rows[0][c], (int, np.integer))
                            else np.float64) for c in cols}
        return {
            "particles": parts,
            "integrator": integ.state_dict(),
            "modules": {str(i): {"class": f"{type(m).__module__}.{type(m).__qualname__}",
                                 "name": m.name, "state": m.state_dict()}
                        for i, m in enumerate(self.modules)},
            "run": {"settings": self._settings(), "loop": lp.to_state(),
                    "diagnostics": {"columns": ",".join(cols), **diag}},
        }

    def load_checkpoint(self, path) -> Path:
        """Continue this run from a checkpoint: :meth:`run` then picks up where it stopped.

        ``path``: the run's output folder (its restart/checkpoint.hdf5, or
        checkpoint.prev.hdf5 when only that exists), the restart/ folder, or a checkpoint file.
        The Simulation must be built as the one that wrote it (same particle count, modules,
        times and settings: each is checked) and not have run. Returns the file read.
        Raises FileNotFoundError, or CheckpointError (a ValueError) naming the file.
        """
        from .io.checkpoint import find_checkpoint, read_checkpoint

        file = find_checkpoint(path)
        self._apply_checkpoint(read_checkpoint(file), file)
        return file

    @classmethod
    def from_checkpoint(cls, path, *, config=None, overrides: Sequence[str] = (),
                        output_dir=None) -> "Simulation":
        """Rebuild a run made from parameters (:meth:`from_config`) from its checkpoint.

        ``path`` as for :meth:`load_checkpoint`. The parameters are the checkpoint's (the
        resolved parameters it echoes), with ``overrides`` ("section.key=value") applied;
        ``config`` (a Config, a file or a mapping) may be given instead and must equal them.
        Only keys in :data:`RESTART_MUTABLE` may differ (``run.threads`` with a warning: the
        continuation is then not bitwise the uninterrupted run); any other difference is a
        ConfigError naming the keys. The run continues in ``output_dir`` (default: the folder
        holding restart/). Call :meth:`run` to continue.
        """
        from .io.checkpoint import CheckpointError, find_checkpoint, read_checkpoint

        file = find_checkpoint(path)
        ck = read_checkpoint(file)
        _check_versions(ck["meta"], file)  # first: another version may not read the rest
        params = ck["meta"].get("parameters")
        if params is None:
            raise CheckpointError(f"{file}: written by a Simulation built in Python (no "
                                  "parameters): build the same Simulation and call "
                                  "load_checkpoint()")
        saved = load_config(json.loads(params))
        if config is None:
            cfg = load_config(json.loads(params), overrides)
        else:
            cfg = config if isinstance(config, Config) else load_config(config, overrides)
        diff = _config_diff(saved.to_dict(), cfg.to_dict())
        fixed = {k: v for k, v in diff.items() if k not in RESTART_MUTABLE}
        if fixed:
            what = "; ".join(f"{k} = {new!r} (checkpoint: {old!r})"
                             for k, (old, new) in sorted(fixed.items()))
            raise ConfigError(f"{file}: cannot change these parameters on a restart: {what}",
                              key=sorted(fixed)[0])
        if "run.threads" in diff:
            log.warning("run.threads changed on restart (%r -> %r): the continuation is not "
                        "bitwise identical to an uninterrupted run", *diff["run.threads"])
        parts = ck["particles"]
        particles = Particles(pos=parts["pos"], vel=parts["vel"], mass=parts["mass"],
                              ids=parts["ids"], ptype=parts["ptype"],
                              softening=parts["softening"], u=parts["u"], rho=parts["rho"],
                              h=parts["h"], extra=dict(parts.get("extra", {})))
        if output_dir is None:
            output_dir = file.parent.parent if file.parent.name == "restart" else file.parent
        sim = cls.from_config(cfg, output_dir=output_dir, _particles=particles)
        sim._apply_checkpoint(ck, file, versions_checked=True)
        return sim

    @classmethod
    def resume(cls, path, *, progress: bool = False, **kwargs) -> RunSummary:
        """``Simulation.from_checkpoint(path, **kwargs).run(progress=progress)``."""
        return cls.from_checkpoint(path, **kwargs).run(progress=progress)

    def _apply_checkpoint(self, ck: dict, file: Path, *, versions_checked: bool = False) -> None:
        from .io.checkpoint import CheckpointError

        if self._ran:
            raise RuntimeError("Simulation.load_checkpoint: this simulation has already run")
        if not versions_checked:
            _check_versions(ck["meta"], file)
        try:
            self._check_settings(ck["run"]["settings"])
            if not self._setup_done:
                for m in self.modules:
                    m.setup(self.particles, mode=self.mode)
                self._setup_done = True
            p = self.particles
            parts = ck["particles"]
            n_ck = np.asarray(parts["mass"]).shape[0]
            if n_ck != p.n and self._sinks is not None and n_ck < p.n:
                # sinks accreted particles before the checkpoint: take its particle set and
                # set the modules up again on it (their saved state then goes in below)
                for key in _PARTICLE_ARRAYS:
                    setattr(p, key, np.array(parts[key]))
                for m in self.modules:
                    m.setup(p, mode=self.mode)
            for key in _PARTICLE_ARRAYS:
                cur, new = getattr(p, key), np.asarray(parts[key])
                if cur.shape != new.shape or cur.dtype != new.dtype:
                    raise ValueError(f"particles.{key} has shape {new.shape} and dtype "
                                     f"{new.dtype}; this run has {cur.shape} {cur.dtype}")
                if cur.flags.writeable:
                    cur[...] = new  # in place: modules may hold references
                else:  # Particles may hold read-only broadcast views (mass, ptype)
                    setattr(p, key, np.array(new))
            p.extra.clear()
            p.extra.update({k: np.array(v) for k, v in parts.get("extra", {}).items()})
            saved = ck["modules"]
            for i, m in enumerate(self.modules):
                entry = saved[str(i)]
                m.load_state_dict(entry["state"])
            loop = _Loop.from_state(ck["run"]["loop"])
            d = ck["run"]["diagnostics"]
            cols = [c for c in d["columns"].split(",") if c]
            n_rows = len(d[cols[0]]) if cols else 0
            rows = [{c: d[c][j].item() for c in cols} for j in range(n_rows)]
        except (KeyError, ValueError, TypeError) as exc:
            if isinstance(exc, CheckpointError):
                raise
            what = f"missing entry {exc}" if isinstance(exc, KeyError) else str(exc)
            raise CheckpointError(f"{file}: does not fit this run: {what}") from None
        self._restored = {"integrator": ck["integrator"], "loop": loop, "diagnostics": rows,
                          "file": str(file)}

    def _check_settings(self, saved: Mapping) -> None:
        mine = self._settings()
        for key, want in mine.items():
            got = saved.get(key, "(missing)")
            same = (np.array_equal(np.asarray(got), want) if isinstance(want, np.ndarray)
                    else got == want)
            if not same:
                raise ValueError(f"{key} is {got!r} in the checkpoint but {want!r} here")

    def _preflight(self, lp: "_Loop") -> None:
        """Before the first step: can output_dir be written, does the output fit on its disk?"""
        if self.output_dir is None:
            return
        from .io.checkpoint import estimated_file_bytes
        from .io.preflight import check_output_dir, estimate_snapshot_bytes

        p = self.particles
        n_gas = int(np.count_nonzero(p.ptype == 0))
        extra = sum(int(v.nbytes) for v in p.extra.values()) // max(p.n, 1)
        need = estimate_snapshot_bytes(p.n, n_gas, len(self.output_times) - lp.k_out,
                                       extra_bytes_per_particle=extra)
        if self.checkpoint_interval_s is not None:
            # the integrator's arrays: ti_begin, ti_end, bins, acc, pot, eps, two index sets;
            # each evolved field with its rate
            n_fields = sum(len(m.fields()) for m in self.modules)
            est = {"particles": {k: getattr(p, k) for k in _PARTICLE_ARRAYS}, **p.extra,
                   "modules": {str(i): m.state_dict() for i, m in enumerate(self.modules)}}
            one = estimated_file_bytes(est) + p.n * (80 + 16 * n_fields) + 200 * 8 * 20
            # a fresh run holds up to three (latest, previous, the one being written); a
            # resumed run has two already
            need += one * (1 if self._restored is not None else 3)
        check_output_dir(self.output_dir, need)

    def _write_snapshot(self, k: int, integ: BlockLeapfrog) -> str:
        from .io import write_snapshot

        path = self.snapshot_path(k)
        self._synchronise(integ)
        extra: dict = {}
        by_type: dict = {}
        for m in self.modules:
            extra.update(m.snapshot_fields())
            for t, fields in m.snapshot_type_fields().items():
                by_type.setdefault(t, {}).update(fields)
        parts = self.particles
        cosmo = {}
        t = integ.time
        if self.clock is not None:
            from .cosmology import gadget_from_canonical

            a = math.exp(t)
            t = a
            parts = parts.copy()
            parts.vel[...] = gadget_from_canonical(self.particles.vel, a)
            c = self.cosmology
            cosmo = {"redshift": 1.0 / a - 1.0, "omega0": c.omega0,
                     "omega_lambda": c.omega_lambda, "hubble_param": c.hubble_param}
        write_snapshot(path, parts, time=t, units=self.units,
                       parameters=self.parameters, acceleration=np.array(integ.acc),
                       potential=np.array(integ.pot), box_size=self.box_size,
                       extra_gas_fields=extra or None, extra_type_fields=by_type or None,
                       **cosmo)
        log.info("snapshot %s at t = %.6g", path, t)
        return str(path)


# ---------------------------------------------------------------------------------------------
# helpers of checkpoints (docs/restarts.md)
# ---------------------------------------------------------------------------------------------

#: Parameters that may differ between a checkpoint and the run that continues from it. Any other
#: difference is an error: the continuation would not be the run that was checkpointed.
RESTART_MUTABLE = frozenset({"output.dir", "output.checkpoint_interval_s", "run.threads"})

_PARTICLE_ARRAYS = ("pos", "vel", "mass", "ids", "ptype", "softening", "u", "rho", "h")


@dataclass
class _Loop:
    """Where run() is, besides the physics: what a checkpoint needs to continue its loop."""

    e0: float | None = None  # E_total of the first row (dE_rel's reference)
    held: dict | None = None  # the latest row, written once its time is known to be final
    last_row_step: int = -10**18
    k_out: int = 0  # next snapshot number
    i_stop: int = 0  # index of the stop (output time or t_end) being integrated to
    snapshots: list = field(default_factory=list)  # snapshot file names written so far
    wall_s: float = 0.0  # wall-clock seconds of the run so far (all sessions)
    li_sum: float = 0.0  # comoving runs: the Layzer-Irvine integral so far
    li_prev: tuple | None = None  # (ln a, integrand) of the last diagnostics row

    def to_state(self) -> dict:
        return {"e0": self.e0, "held": None if self.held is None else dict(self.held),
                "last_row_step": int(self.last_row_step), "k_out": int(self.k_out),
                "i_stop": int(self.i_stop), "snapshots": json.dumps(self.snapshots),
                "wall_s": float(self.wall_s), "li_sum": float(self.li_sum),
                "li_prev": json.dumps(self.li_prev)}

    @classmethod
    def from_state(cls, d: Mapping) -> "_Loop":
        prev = json.loads(d["li_prev"]) if "li_prev" in d else None
        return cls(e0=d["e0"], held=None if d["held"] is None else dict(d["held"]),
                   last_row_step=int(d["last_row_step"]), k_out=int(d["k_out"]),
                   i_stop=int(d["i_stop"]), snapshots=list(json.loads(d["snapshots"])),
                   wall_s=float(d["wall_s"]), li_sum=float(d.get("li_sum", 0.0)),
                   li_prev=None if prev is None else tuple(prev))


def _config_diff(old: Mapping, new: Mapping, prefix: str = "") -> dict:
    """{"section.key": (old, new)} for every leaf that differs between two to_dict()s."""
    out = {}
    for key in sorted(set(old) | set(new), key=str):
        a, b = old.get(key), new.get(key)
        name = f"{prefix}{key}"
        if isinstance(a, Mapping) and isinstance(b, Mapping):
            out.update(_config_diff(a, b, name + "."))
        elif a != b:
            out[name] = (a, b)
    return out


def _check_versions(meta: Mapping, file) -> None:
    """Refuse a checkpoint of another treesph version; warn where the bitwise guarantee of
    the continuation is lost (numba version, changed source, thread count)."""
    import numba

    from . import __version__
    from .io.checkpoint import CheckpointError, source_hash

    v = meta.get("treesph_version")
    if v != __version__:
        raise CheckpointError(f"{file}: written by treesph {v}, this is treesph {__version__}; "
                              f"continue the run with treesph {v}")
    for key, now, what in (("numba_version", numba.__version__, "numba version"),
                           ("source_hash", source_hash(), "treesph source (hash)"),
                           ("threads", int(numba.get_num_threads()), "Numba thread count")):
        if meta.get(key) != now:
            log.warning("%s: the %s differs from the run that wrote it (%r, now %r): the "
                        "continuation is not guaranteed bitwise identical", file, what,
                        meta.get(key), now)


# ---------------------------------------------------------------------------------------------
# helpers of from_config
# ---------------------------------------------------------------------------------------------

def _make_sph(cfg: Config, particles: Particles, where: str) -> ForceModule:
    """The SPH module from the [hydro] section (imported here: hydro imports this module)."""
    from .hydro.eos import EOS
    from .hydro.module import SPH

    hy = cfg.hydro
    if hy.eos == "adiabatic":
        eos = EOS.adiabatic(hy.gamma)
    elif hy.eos == "isothermal":
        eos = EOS.isothermal(hy.sound_speed, hy.gamma)
    else:
        eos = EOS.locally_isothermal(hy.sound_speed, hy.R0, hy.q, gamma=hy.gamma)
    gas = particles.ptype == 0
    if hy.init_u is not None and hy.init_u > 0:
        zero = gas & (particles.u == 0)
        particles.u[zero] = hy.init_u
    if hy.min_u > 0:
        particles.u[gas] = np.maximum(particles.u[gas], hy.min_u)
    return SPH(eos, kernel=hy.kernel, n_ngb=hy.n_ngb, courant=hy.courant, alpha=hy.alpha_visc,
               switch=hy.viscosity_switch, alpha_min=hy.alpha_min, alpha_u=hy.conductivity,
               beta=hy.visc_beta, box=hy.box, h_min=hy.h_min,
               h_max=hy.h_max if hy.h_max is not None else math.inf,
               h_tolerance=hy.h_tolerance, limiter=hy.limiter, limiter_factor=hy.limiter_factor,
               u_min=hy.min_u)


def _make_cosmology(cfg: Config, where: str):
    """The :class:`treesph.cosmology.Cosmology` of a comoving run, or None."""
    c = cfg.cosmology
    if not c.enabled:
        return None
    from .cosmology import Cosmology

    ts = cfg.timestepping
    if not ts.t_begin > 0:
        raise ConfigError(f"{where}: timestepping.t_begin is the initial scale factor in a "
                          f"comoving run and must be > 0, got {ts.t_begin!r}",
                          key="timestepping.t_begin", value=ts.t_begin)
    try:
        if c.H0 is not None:
            return Cosmology(omega0=c.omega0, omega_lambda=c.omega_lambda,
                             hubble_param=c.hubble_param, omega_baryon=c.omega_baryon,
                             hubble0=c.H0)
        if cfg.units.is_dimensionless:
            raise ConfigError(f"{where}: cosmology.H0 is required in a dimensionless run (no "
                              "[units]): give H0 in code units", key="cosmology.H0")
        return Cosmology.from_units(cfg.units, c.omega0, c.omega_lambda, c.hubble_param,
                                    omega_baryon=c.omega_baryon)
    except ConfigError:
        raise
    except ValueError as exc:
        raise ConfigError(f"{where}: cosmology: {exc}", key="cosmology") from None


def _set_threads(threads: int, where: str) -> None:
    if not threads:
        return
    import numba

    most = numba.config.NUMBA_NUM_THREADS
    if threads > most:
        raise ConfigError(f"{where}: run.threads = {threads}: expected at most {most} (the "
                          f"cores Numba found)", key="run.threads", value=threads,
                          expected=f"<= {most}")
    numba.set_num_threads(int(threads))


def _make_particles(cfg: Config, where: str) -> Particles:
    ics = cfg.ics
    if ics.type == "file":
        from .io import read_snapshot

        try:
            particles, _t = read_snapshot(ics.file).to_particles()
        except FileNotFoundError:
            raise ConfigError(f"{where}: ics.file = {ics.file!r}: file not found",
                              key="ics.file", value=ics.file) from None
        return particles
    from .ics import make_ics

    try:
        return make_ics(ics.type, ics.params, cfg.units, seed=cfg.run.seed)
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{where}: ics.params: {exc}", key="ics.params",
                          value=ics.params) from None
