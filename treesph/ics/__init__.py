"""Initial conditions: generators by name, with parameters converted to code units.

``make_ics(type, params, units, seed)`` looks the generator up in a registry, checks that every
key of ``params`` is a parameter it takes (an unknown key is an error naming it), converts each
dimensional value with ``units.to_code(value, dimension)`` and calls the generator. Other IC
modules add themselves with :func:`register_ics`.

Built in (treesph.ics.nbody): ``plummer``, ``hernquist``, ``kepler``, ``cold_sphere``;
(treesph.ics.hydro): ``sod_tube``, ``sedov_blast``, ``noh``; ``glass`` (treesph.ics.glass);
``evrard`` (treesph.ics.evrard).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping

from ..particles import Particles
from .evrard import evrard
from .glass import glass
from .hydro import lattice, noh_sphere, sedov_blast, sod_tube
from .nbody import cold_sphere, hernquist, kepler, plummer

__all__ = ["make_ics", "register_ics", "ics_types", "plummer", "hernquist", "kepler",
           "cold_sphere", "glass", "lattice", "sod_tube", "sedov_blast", "noh_sphere"]


@dataclass(frozen=True)
class _ICSpec:
    fn: Callable[..., Particles]
    dimensions: Mapping[str, str | None]  # parameter -> dimension for units.to_code (None: as is)
    seeded: bool  # takes a ``seed`` keyword
    uses_G: bool  # takes a ``G`` keyword (filled from units.G when not given)
    uses_units: bool = False  # takes a ``units`` keyword (the run's UnitSystem)


_REGISTRY: dict[str, _ICSpec] = {}


def register_ics(name: str, fn: Callable[..., Particles], dimensions: Mapping[str, str | None],
                 *, seeded: bool = True, uses_G: bool = False,
                 uses_units: bool = False) -> None:
    """Make ``fn`` available to :func:`make_ics` as ``name``.

    ``dimensions`` maps every parameter ``fn`` accepts through ``params`` to the dimension name
    understood by ``UnitSystem.to_code`` ("length", "mass", "velocity", ...) or None for values
    passed as they are (counts, eccentricities, strings). ``seed`` and ``G`` are handled by
    make_ics and must not appear in ``dimensions``. ``uses_units``: ``fn`` takes the run's
    UnitSystem as ``units=`` (not passed in a dimensionless run).
    """
    if not callable(fn):
        raise ValueError(f"register_ics({name!r}): fn must be callable, got {fn!r}")
    for reserved in ("seed", "G", "units"):
        if reserved in dimensions:
            raise ValueError(f"register_ics({name!r}): {reserved!r} is handled by make_ics; "
                             "do not list it in dimensions")
    _REGISTRY[name] = _ICSpec(fn, dict(dimensions), seeded, uses_G, uses_units)


def ics_types() -> list[str]:
    """Names accepted by :func:`make_ics`."""
    return sorted(_REGISTRY)


def make_ics(type: str, params: Mapping[str, Any] | None = None, units=None,
             seed: int | None = None) -> Particles:
    """Build initial conditions by name.

    Parameters
    ----------
    type : a name from :func:`ics_types` (e.g. "plummer").
    params : keyword parameters of that generator. Dimensional values may be plain numbers
        (code units) or anything ``units.to_code`` accepts ("10 kpc", astropy Quantities).
        ``G``, if given, must be a plain number in code units; by default it is ``units.G``
        (1 without units). A ``seed`` key is accepted when the ``seed`` argument is None.
    units : an object with ``to_code(value, dimension)`` (treesph.units.UnitSystem), or None
        for plain numbers in code units.
    seed : random seed for seeded generators (default 0).
    """
    if type not in _REGISTRY:
        raise ValueError(f"make_ics: unknown IC type {type!r}; known types: "
                         f"{', '.join(ics_types())}")
    spec = _REGISTRY[type]
    params = dict(params or {})

    if "seed" in params:
        if seed is not None and params["seed"] != seed:
            raise ValueError(f"make_ics({type!r}): seed given twice, params seed="
                             f"{params['seed']!r} and seed={seed!r}")
        seed = params.pop("seed")
    allowed = set(spec.dimensions) | ({"G"} if spec.uses_G else set())
    unknown = sorted(set(params) - allowed)
    if unknown:
        raise ValueError(
            f"make_ics({type!r}): unknown parameter(s) {', '.join(map(repr, unknown))}; "
            f"accepted: {', '.join(sorted(allowed | ({'seed'} if spec.seeded else set())))}"
        )
    if seed is not None and not spec.seeded:
        seed = None  # deterministic generator (e.g. kepler): the seed has nothing to do

    kwargs: dict[str, Any] = {}
    for key, value in params.items():
        dim = spec.dimensions.get(key)
        if key == "G":
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"make_ics({type!r}): G must be a plain number in code units, "
                                 f"got {value!r}")
            kwargs[key] = float(value)
        elif dim is None or units is None:
            kwargs[key] = value
        else:
            kwargs[key] = units.to_code(value, dim)
    if spec.uses_G and "G" not in kwargs and units is not None:
        kwargs["G"] = float(units.G)
    if spec.uses_units and units is not None and not getattr(units, "is_dimensionless", False):
        kwargs["units"] = units
    if spec.seeded:
        kwargs["seed"] = 0 if seed is None else seed
    return spec.fn(**kwargs)


_SPHERE = {"n": None, "M": "mass", "a": "length", "r_max": "length", "softening": "length"}
register_ics("plummer", plummer, _SPHERE, uses_G=True)
register_ics("hernquist", hernquist, _SPHERE, uses_G=True)
register_ics("kepler", kepler,
             {"m1": "mass", "m2": "mass", "a": "length", "e": None, "phase": None,
              "softening": "length"}, seeded=False, uses_G=True)
register_ics("cold_sphere", cold_sphere,
             {"n": None, "M": "mass", "R": "length", "softening": "length"})

# hydro set-ups: deterministic lattices (no seed); kind/kernel/n_ngb/gamma are plain values
_GAS = {"gamma": None, "kind": None, "kernel": None, "n_ngb": None}
register_ics("sod_tube", sod_tube,
             {"n": None, "box": "length", "rho_L": "density", "P_L": "pressure",
              "v_L": "velocity", "rho_R": "density", "P_R": "pressure", "v_R": "velocity",
              **_GAS}, seeded=False)
register_ics("sedov_blast", sedov_blast,
             {"n": None, "box": "length", "rho0": "density", "P0": "pressure", "E": "energy",
              "r_inject": "length", **_GAS}, seeded=False)
register_ics("noh", noh_sphere,
             {"n": None, "R": "length", "rho0": "density", "v0": "velocity",
              "P0": "pressure", **_GAS}, seeded=False)
register_ics("glass", glass, {"n": None, "box": "length", "rho0": "density", "P0": "pressure",
                              "gamma": None, "steps": None, "kernel": None})
register_ics("evrard", evrard,
             {"n": None, "M": "mass", "R": "length", "u0": "specific_energy",
              "softening": "length", "method": None, "kernel": None, "n_ngb": None},
             uses_G=True)
from . import disc as _disc  # noqa: E402,F401  (registers the "disc" and "ring" ICs)
from . import cosmo as _cosmo  # noqa: E402,F401  (registers "cosmo_box", "zeldovich_pancake")
from . import relax as _relax  # noqa: E402,F401  (registers "evrard_relaxed")
