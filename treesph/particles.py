"""Particles: a structure of float64 arrays in code units.

Every physics array is float64 and contiguous; ``ids`` (uint64) survive every reorder, so
output can always be sorted back by id. ``ptype`` follows GADGET's meaning (0 gas, 1 halo/dark
matter, 2 disc, 3 bulge, 4 stars, 5 sinks/black holes).

Gas-only fields (``u``, ``rho``, ``h``) are full-length arrays (zero for non-gas particles) so
that kernels can index them with the same particle index as positions.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Particles", "PARTICLE_TYPES"]

PARTICLE_TYPES = {0: "gas", 1: "halo", 2: "disc", 3: "bulge", 4: "stars", 5: "sinks"}


def _as_f64(name: str, a, shape: tuple) -> np.ndarray:
    arr = np.ascontiguousarray(a, dtype=np.float64)
    if arr.shape != shape:
        raise ValueError(f"Particles.{name}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.argmax(~np.isfinite(arr).reshape(shape[0], -1).all(axis=1)))
        raise ValueError(f"Particles.{name}: non-finite value at particle index {bad}")
    return arr


@dataclass
class Particles:
    """Particle data in code units (structure of arrays).

    Attributes
    ----------
    pos, vel : (N, 3) float64
    mass : (N,) float64, strictly positive
    ids : (N,) uint64, unique
    ptype : (N,) int8, GADGET particle type 0-5
    softening : (N,) float64, Plummer-equivalent gravitational softening eps
    u : (N,) float64, specific internal energy (gas; 0 otherwise)
    rho : (N,) float64, density (gas; 0 otherwise)
    h : (N,) float64, SPH kernel support radius (gas; 0 otherwise)
    """

    pos: np.ndarray
    vel: np.ndarray
    mass: np.ndarray
    ids: np.ndarray = None
    ptype: np.ndarray = None
    softening: np.ndarray = None
    u: np.ndarray = None
    rho: np.ndarray = None
    h: np.ndarray = None
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        pos = np.asarray(self.pos)
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise ValueError(f"Particles.pos: expected shape (N, 3), got {pos.shape}")
        n = pos.shape[0]
        self.pos = _as_f64("pos", pos, (n, 3))
        self.vel = _as_f64("vel", self.vel, (n, 3))
        self.mass = _as_f64("mass", np.broadcast_to(self.mass, (n,)), (n,))
        if not self.mass.flags.writeable:  # broadcast_to gives a read-only view
            self.mass = self.mass.copy()
        if n and np.any(self.mass <= 0):
            i = int(np.argmax(self.mass <= 0))
            raise ValueError(
                f"Particles.mass: must be > 0, particle index {i} has mass {self.mass[i]!r}"
            )
        if self.ids is None:
            self.ids = np.arange(1, n + 1, dtype=np.uint64)
        self.ids = np.ascontiguousarray(self.ids, dtype=np.uint64)
        if self.ids.shape != (n,):
            raise ValueError(f"Particles.ids: expected shape ({n},), got {self.ids.shape}")
        if n and np.unique(self.ids).size != n:
            raise ValueError("Particles.ids: particle IDs must be unique")
        if self.ptype is None:
            self.ptype = np.ones(n, dtype=np.int8)
        self.ptype = np.ascontiguousarray(np.broadcast_to(self.ptype, (n,)), dtype=np.int8)
        if not self.ptype.flags.writeable:
            self.ptype = self.ptype.copy()
        if n and (self.ptype.min() < 0 or self.ptype.max() > 5):
            raise ValueError("Particles.ptype: GADGET particle types are 0..5")
        for name in ("softening", "u", "rho", "h"):
            val = getattr(self, name)
            val = np.zeros(n) if val is None else np.broadcast_to(val, (n,))
            setattr(self, name, _as_f64(name, val, (n,)).copy())
        if n and np.any(self.softening < 0):
            raise ValueError("Particles.softening: must be >= 0")

    @property
    def n(self) -> int:
        return self.pos.shape[0]

    def __len__(self) -> int:
        return self.n

    def copy(self) -> "Particles":
        return Particles(
            pos=self.pos.copy(), vel=self.vel.copy(), mass=self.mass.copy(),
            ids=self.ids.copy(), ptype=self.ptype.copy(), softening=self.softening.copy(),
            u=self.u.copy(), rho=self.rho.copy(), h=self.h.copy(),
            extra={k: np.copy(v) for k, v in self.extra.items()},
        )

    def remove(self, keep: np.ndarray) -> None:
        """Keep only the particles where the boolean mask ``keep`` (N,) is True, in place
        (every array, ``extra`` included, is replaced by its kept rows, in the same order)."""
        keep = np.asarray(keep)
        if keep.dtype != np.bool_ or keep.shape != (self.n,):
            raise ValueError(f"Particles.remove: keep must be a boolean mask of shape "
                             f"({self.n},), got {keep.dtype} {keep.shape}")
        for name in ("pos", "vel", "mass", "ids", "ptype", "softening", "u", "rho", "h"):
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[keep]))
        self.extra = {k: np.ascontiguousarray(np.asarray(v)[keep]) for k, v in self.extra.items()}

    def kinetic_energy(self) -> float:
        return float(0.5 * np.sum(self.mass * np.einsum("ij,ij->i", self.vel, self.vel)))

    def momentum(self) -> np.ndarray:
        return (self.mass[:, None] * self.vel).sum(axis=0)

    def angular_momentum(self) -> np.ndarray:
        return (self.mass[:, None] * np.cross(self.pos, self.vel)).sum(axis=0)

    def centre_of_mass(self) -> np.ndarray:
        return (self.mass[:, None] * self.pos).sum(axis=0) / self.mass.sum()
