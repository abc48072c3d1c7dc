"""Parameter files (TOML): schema, defaults, validation, units.

A run is described by a TOML file with one table per section ([run], [units], [ics], [gravity],
[timestepping], [output]). ``load_config`` reads it (or a dict), applies ``--set
section.key=value`` overrides, checks every value against the declarative ``SCHEMA`` and converts
values that carry a dimension to code-unit floats with the run's ``UnitSystem``: a plain number
is taken as code units, a string like ``"10 kpc"`` is converted.

The schema is data: ``SCHEMA`` maps a section name to a dict of ``key -> Param(type, default,
dimension, doc, choices, ...)``. A later feature adds its section by adding one such dict (and,
optionally, a line of prose to ``SECTION_DOCS``). Sections are resolved in ``SCHEMA`` order, so a
derived default or a range rule may read the resolved values of earlier sections.

``schema_markdown()`` renders the reference table that docs/parameters.md is generated from:
``python -m treesph.config > docs/parameters.md``.
"""

from __future__ import annotations

import copy
import difflib
import math
import numbers
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

try:  # Python >= 3.11
    import tomllib as _toml
except ModuleNotFoundError:  # Python 3.10: the same parser, packaged as tomli
    import tomli as _toml

from .units import UnitSystem

__all__ = [
    "ConfigError",
    "Config",
    "ConfigSection",
    "Derived",
    "Param",
    "REQUIRED",
    "Rule",
    "SCHEMA",
    "SECTION_DOCS",
    "When",
    "load_config",
    "schema_markdown",
]


class ConfigError(ValueError):
    """A parameter file or override is invalid.

    Attributes: ``key`` ("section.key" or None), ``value`` (as given) and ``expected`` (what
    would have been valid), besides the full message.
    """

    def __init__(self, message: str, *, key: str | None = None, value: Any = None,
                 expected: str | None = None):
        super().__init__(message)
        self.key = key
        self.value = value
        self.expected = expected


# ---------------------------------------------------------------------------------------------
# Schema vocabulary
# ---------------------------------------------------------------------------------------------

class _Required:
    def __repr__(self):
        return "REQUIRED"


REQUIRED = _Required()  # a Param default: the key must be given


@dataclass(frozen=True)
class _Ctx:
    """What rules and derived defaults can see while a section is being resolved."""

    sec: dict  # this section's values so far (code units)
    cfg: dict  # earlier sections, resolved
    given: frozenset  # keys of this section that the user gave
    units: UnitSystem


@dataclass(frozen=True)
class Derived:
    """A default computed from other values: ``fn(ctx) -> value``; ``doc`` shows in the table."""

    fn: Callable[[_Ctx], Any]
    doc: str


@dataclass(frozen=True)
class Rule:
    """A check on a resolved value: ``pred(value, ctx) -> bool``. ``doc`` shows in the table and
    is the "expected ..." of the error; ``explain(ctx)`` may add the actual numbers."""

    pred: Callable[[Any, _Ctx], bool]
    doc: str
    explain: Callable[[_Ctx], str] | None = None


@dataclass(frozen=True)
class When:
    """Condition for a key that is required only sometimes (``pred(ctx) -> bool``)."""

    pred: Callable[[_Ctx], bool]
    doc: str


@dataclass(frozen=True)
class Param:
    """One key of a section.

    type: "str", "int", "float", "bool", "path", "table" (a free sub-table, kept raw) or "list"
        (a list of floats). An "int" is accepted for a "float"; a bool is never a number.
    default: a value, ``None`` (unset), ``REQUIRED`` or ``Derived(...)``. Defaults of
        dimensional keys are in code units.
    dimension: a ``treesph.units.DIMENSIONS`` name: the value may be a units string or
        Quantity and is converted to code units; None for plain values.
    choices: the allowed values of an enum.
    rules: range checks; required_if: a When for conditionally required keys.
    """

    type: str
    default: Any = None
    dimension: str | None = None
    doc: str = ""
    choices: tuple | None = None
    rules: tuple = ()
    required_if: When | None = None


# -- rule helpers ------------------------------------------------------------------------------

def _gt(x):
    return Rule(lambda v, c: v > x, f"> {x}")


def _ge(x):
    return Rule(lambda v, c: v >= x, f">= {x}")


def _le(x):
    return Rule(lambda v, c: v <= x, f"<= {x}")


_NONEMPTY = Rule(lambda v, c: len(v.strip()) > 0, "a non-empty string")

# Derived output times are capped so that a tiny interval is an error, not a huge list.
_MAX_OUTPUTS = 100_000
# Slack when counting interval outputs up to t_end: an interval that divides the run exactly
# (10 / 0.1) must give the last snapshot at t_end despite round-off (~1e-15 relative).
_COUNT_SLACK = 1e-9
# dt_min may sit at the smallest bin dt_max * 2**-max_bins up to this relative round-off.
_BIN_RTOL = 1e-12
# times echoed next to interval must match the interval's list to round-off.
_ECHO_RTOL = 1e-12
# The block-step integer timeline holds 2**max_bins ticks per dt_max in an int64; the
# integrator keeps 2**52 as its limit (docs/integrator.md) so that ticks stay exact in float64.
_MAX_BINS = 52


def _smallest_bin(c: _Ctx):
    """dt_max / 2**max_bins, or None while max_bins is out of range (its own rule reports)."""
    nb = c.sec["max_bins"]
    return c.sec["dt_max"] * 2.0 ** -nb if 1 <= nb <= _MAX_BINS else None


def _echo_of_interval(c: _Ctx) -> bool:
    """times given with interval is allowed only as the resolved echo of that interval (what
    Config.to_dict() writes), so that load_config(cfg.to_dict()) loads back."""
    if not (c.sec["interval"] > 0):
        return False
    expect = _output_times(c)
    got = c.sec["times"]
    return expect is not None and len(expect) == len(got) and all(
        abs(a - b) <= _ECHO_RTOL * max(abs(a), abs(b)) for a, b in zip(expect, got))


def _ts(c: _Ctx) -> dict:
    return c.cfg["timestepping"]


def _n_outputs(c: _Ctx) -> int:
    """Snapshots first, first + interval, ... <= t_end (integer count, with round-off slack)."""
    first = c.sec["first"] if c.sec.get("first") is not None else _ts(c)["t_begin"]
    span = (_ts(c)["t_end"] - first) / c.sec["interval"]
    return int(math.floor(span + _COUNT_SLACK)) + 1 if span >= 0 else 0


def _output_times(c: _Ctx):
    t_begin, t_end = _ts(c)["t_begin"], _ts(c)["t_end"]
    interval = c.sec.get("interval")
    if interval is None:
        return [t_begin, t_end]
    first = c.sec.get("first")
    if first is None:
        first = t_begin
    if not (interval > 0 and first is not None and t_begin <= first <= t_end):
        return None  # the rules on interval / first report the problem
    n = _n_outputs(c)
    if n > _MAX_OUTPUTS:
        return None
    return [min(first + k * interval, t_end) for k in range(n)]


# ---------------------------------------------------------------------------------------------
# The schema
# ---------------------------------------------------------------------------------------------

RUN = {
    "name": Param("str", "run", None, "Run name, echoed into snapshots and diagnostics.",
                  rules=(_NONEMPTY,)),
    "seed": Param("int", 42, None, "Seed for every random draw (ICs, glass relaxation): the same "
                  "seed gives the same run.", rules=(_ge(0),)),
    "threads": Param("int", 0, None, "Numba threads; 0 = all cores.", rules=(_ge(0),)),
}

UNITS = {
    "length": Param("str", None, None, "Code length unit, e.g. \"1 kpc\" (GADGET's "
                    "UnitLength_in_cm)."),
    "mass": Param("str", None, None, "Code mass unit, e.g. \"1e10 Msun\" (GADGET's "
                  "UnitMass_in_g)."),
    "velocity": Param("str", None, None, "Code velocity unit, e.g. \"1 km/s\" (GADGET's "
                      "UnitVelocity_in_cm_per_s). The time unit is length / velocity."),
    "G": Param("float", None, None, "Gravitational constant in code units. Default: 1 when no "
               "units are set, else computed from astropy.constants.G. Give it only in a "
               "dimensionless system, or with one of length/mass/velocity left out (that unit "
               "is then derived from G).", rules=(_gt(0),)),
}

def _ics_types() -> tuple:
    from .ics import ics_types

    return tuple(ics_types())


ICS = {
    "type": Param("str", REQUIRED, None, "Initial-conditions generator, or \"file\" to read "
                  "particles from a file.",
                  choices=(*_ics_types(), "file")),
    "file": Param("path", None, None, "IC file to read; a relative path is taken relative to "
                  "the parameter file's folder.",
                  required_if=When(lambda c: c.sec["type"] == "file", "when type = \"file\"")),
    "params": Param("table", {}, None, "Sub-table [ics.params]: keyword arguments for the "
                    "generator, kept as given (values may be units strings such as \"1 kpc\"; "
                    "the generator validates and converts them with the run's units)."),
}

GRAVITY = {
    "enabled": Param("bool", True, None, "Self-gravity on or off."),
    "method": Param("str", "tree", None, "Tree walk or direct summation (O(N^2), the accuracy "
                    "reference).", choices=("tree", "direct")),
    "theta": Param("float", 0.5, None, "Barnes-Hut opening angle: a node of size l at distance "
                   "d is used whole when l/d < theta (criterion = \"geometric\").",
                   rules=(_gt(0),)),
    "criterion": Param("str", "geometric", None, "Node-opening criterion: Barnes-Hut geometric, "
                       "or GADGET-2's relative criterion G M l^2 / d^4 <= alpha |a_old|.",
                       choices=("geometric", "relative")),
    "alpha": Param("float", 0.005, None, "Tolerance of the relative criterion (GADGET-2's "
                   "ErrTolForceAcc).", rules=(_gt(0),)),
    "quadrupole": Param("bool", True, None, "Add node quadrupole moments to the monopoles."),
    "kernel": Param("str", "spline", None, "Softening kernel: GADGET-2's spline (support 2.8 "
                    "eps) or Plummer.", choices=("spline", "plummer")),
    "softening": Param("float", None, "length", "Plummer-equivalent softening length eps.",
                       rules=(_ge(0),),
                       required_if=When(lambda c: c.sec["enabled"]
                                        and c.sec.get("softening_by_type") is None,
                                        "when enabled = true and softening_by_type is not "
                                        "given")),
    "softening_by_type": Param("list", None, "length", "Plummer-equivalent eps for each GADGET "
                               "particle type 0..5 (six values; GADGET-2's Softening{Gas,Halo,"
                               "Disk,Bulge,Stars,Bndry}); overrides softening. A pair is "
                               "softened with the larger eps of its two particles.",
                               rules=(Rule(lambda v, c: v is None or (len(v) == 6 and
                                                                     min(v) >= 0),
                                           "six values >= 0"),)),
    "adaptive_softening": Param("bool", False, None, "Gas softening at the SPH h (eps = h / "
                                "2.8, spline support h) with the mean pair rule and Price & "
                                "Monaghan's (2007) correction force, so energy is conserved; "
                                "other types keep their fixed softening. Needs hydro; open "
                                "boundaries. See docs/adaptive_softening.md."),
    "leaf_size": Param("int", 16, None, "Most particles in a tree leaf (bucket).",
                       rules=(_ge(1),)),
    "box": Param("float", None, "length", "Periodic cubic box side L for gravity (GADGET's "
                 "BoxSize with PeriodicBoundariesOn): TreePM or Ewald forces with the mean "
                 "density removed; particles live in [0, L)^3. Default: hydro.box when that is "
                 "a cube, else open boundaries.", rules=(_gt(0),)),
    "periodic_method": Param("str", "treepm", None, "Periodic gravity: TreePM (GADGET-2: "
                             "mesh long range, tree short range), the tree with the Ewald "
                             "correction of every node (GADGET-2 without PMGRID), or direct "
                             "summation with the Ewald correction (O(N^2), the reference).",
                             choices=("treepm", "tree_ewald", "ewald")),
    "pm_grid": Param("int", None, None, "TreePM mesh cells per side (GADGET's PMGRID). "
                     "Default: the power of two at or above N^(1/3).", rules=(_ge(8),)),
    "asmth": Param("float", 1.25, None, "TreePM split scale r_s in mesh cells (GADGET's "
                   "ASMTH).", rules=(_gt(0),)),
    "rcut": Param("float", 4.5, None, "TreePM short-range cut-off in units of r_s (GADGET's "
                  "RCUT).", rules=(_gt(0),)),
}

COSMOLOGY = {
    "enabled": Param("bool", False, None, "Comoving integration (GADGET's "
                     "ComovingIntegrationOn): timestepping.t_begin, t_end and the output "
                     "times are scale factors a, dt_max is the largest step in ln a, positions "
                     "are comoving and velocities GADGET's u = v_pec / sqrt(a) in the ICs and "
                     "snapshots. See docs/cosmology.md."),
    "omega0": Param("float", 0.3, None, "Matter density parameter Omega_m (GADGET's "
                    "Omega0).", rules=(_gt(0),)),
    "omega_lambda": Param("float", 0.7, None, "Cosmological-constant density parameter "
                          "(GADGET's OmegaLambda).", rules=(_ge(0),)),
    "omega_baryon": Param("float", 0.0, None, "Baryon density parameter (GADGET's "
                          "OmegaBaryon); recorded, used by IC generators.", rules=(_ge(0),)),
    "hubble_param": Param("float", 0.7, None, "h = H0 / (100 km/s/Mpc) (GADGET's "
                          "HubbleParam). H0 in code units follows from the units section "
                          "with lengths in units of h^-1 (GADGET's convention: 1 kpc means "
                          "1 kpc/h, so H0 = 0.1 in GADGET's units whatever h is).",
                          rules=(_gt(0),)),
    "H0": Param("float", None, None, "Hubble constant in code units (inverse code time). "
                "Default: 100 km/s/Mpc in the units of the units section (lengths in h^-1); "
                "give it for a dimensionless run.", rules=(_gt(0),)),
}

SINKS = {
    "enabled": Param("bool", False, None, "Sink particles: the particles of type 5 in the "
                     "initial conditions become accreting point masses (treesph.sinks; "
                     "docs/sinks.md). Their pairs with everything are summed directly; the "
                     "self-gravity tree leaves them out."),
    "accretion_radius": Param("list", [0.0], "length", "Accretion radius r_acc: one value, or "
                              "one per sink in the order of the type-5 particles; 0: that "
                              "sink does not accrete.", rules=(
                                  Rule(lambda v, c: len(v) >= 1 and min(v) >= 0,
                                       "one or more values >= 0"),)),
    "softening": Param("list", [0.0], "length", "Plummer-equivalent softening eps of the "
                       "sinks (spline, exactly Newtonian beyond 2.8 eps): one value or one per "
                       "sink. 0 makes them unsoftened point masses.", rules=(
                           Rule(lambda v, c: len(v) >= 1 and min(v) >= 0,
                                "one or more values >= 0"),)),
    "check_bound": Param("bool", True, None, "Accrete only gas that is bound to the sink, "
                         "with less angular momentum than a circular orbit at r_acc, and most "
                         "bound to it (Bate, Bonnell & Price 1995); false: every gas particle "
                         "inside r_acc."),
    "accrete": Param("bool", True, None, "false: the sinks never accrete (point masses that "
                     "move)."),
    "eta": Param("float", 0.025, None, "A particle's step is at most this fraction of its "
                 "circular orbital period about the sinks.", rules=(_gt(0),)),
}

_HYDRO_ON = When(lambda c: c.sec["enabled"], "when enabled = true")
_ISO = When(lambda c: c.sec["enabled"] and c.sec["eos"] != "adiabatic",
            "when eos is isothermal or locally_isothermal")

HYDRO = {
    "enabled": Param("bool", False, None, "SPH for the gas (particle type 0)."),
    "kernel": Param("str", "cubic", None, "SPH kernel (h = its support radius, GADGET's "
                    "convention): M4 cubic spline, Wendland C2 or C4.",
                    choices=("cubic", "wendland_c2", "wendland_c4")),
    "n_ngb": Param("float", None, None, "Neighbour number N = 4/3 pi h^3 rho / m that fixes h "
                   "(GADGET-2's DesNumNgb). Default: 58 (cubic), 100 (wendland_c2), 200 "
                   "(wendland_c4).", rules=(Rule(lambda v, c: v is None or v > 5, "> 5"),)),
    "h_tolerance": Param("float", 1e-5, None, "Convergence of the h iteration, |dh| / h.",
                         rules=(_gt(0),)),
    "h_min": Param("float", 0.0, "length", "Smallest h (support).", rules=(_ge(0),)),
    "h_max": Param("float", None, "length", "Largest h (default: none; a periodic box caps h "
                   "below half its side).", rules=(Rule(lambda v, c: v is None or v > 0,
                                                         "> 0"),)),
    "eos": Param("str", "adiabatic", None, "Equation of state: adiabatic (the entropy "
                 "A = P / rho^gamma is evolved), isothermal, or locally isothermal "
                 "c_s = sound_speed (R / R0)^-q.",
                 choices=("adiabatic", "isothermal", "locally_isothermal")),
    "gamma": Param("float", 5.0 / 3.0, None, "Adiabatic index.", rules=(_gt(1),)),
    "sound_speed": Param("float", None, "velocity", "Isothermal sound speed (at R0 for "
                         "locally_isothermal).", rules=(Rule(lambda v, c: v is None or v > 0,
                                                             "> 0"),), required_if=_ISO),
    "R0": Param("float", 1.0, "length", "Reference radius of the locally isothermal EOS.",
                rules=(_gt(0),)),
    "q": Param("float", 0.25, None, "Power of the locally isothermal c_s(R) ~ R^-q.",
               rules=(_ge(0),)),
    "alpha_visc": Param("float", 0.8, None, "Artificial viscosity alpha (Monaghan 1997 "
                        "signal velocity; GADGET-2's ArtBulkViscConst).", rules=(_ge(0),)),
    "viscosity_switch": Param("str", "balsara", None, "Viscosity switch: Balsara (1995) "
                              "against shear viscosity; Cullen & Dehnen (2010) time-dependent "
                              "alpha in [alpha_min, alpha_visc]; disc: on receding pairs "
                              "too, no switch, a Shakura-Sunyaev alpha_SS = alpha_visc h / "
                              "(20 H) for discs (Lodato & Price 2010); or none.",
                              choices=("balsara", "cullen_dehnen", "disc", "none")),
    "visc_beta": Param("float", 3.0, None, "Coefficient beta of the viscosity's signal "
                       "velocity v_sig = c_i + c_j - beta w_ij (Monaghan 1997: 3, the quadratic "
                       "term; 0 keeps the linear term alone, the one the disc form's alpha_SS "
                       "describes; the Courant step always uses 3).", rules=(_ge(0),)),
    "alpha_min": Param("float", 0.0, None, "Floor of the Cullen & Dehnen alpha.",
                       rules=(_ge(0),)),
    "conductivity": Param("float", 0.0, None, "Artificial conductivity alpha_u (Price 2008) "
                          "for contact discontinuities; 0 = off.", rules=(_ge(0),)),
    "courant": Param("float", 0.15, None, "Courant factor C of dt = 2 C h / v_sig (GADGET-2's "
                     "CourantFac, h the support).", rules=(_gt(0),)),
    "limiter": Param("bool", True, None, "Saitoh & Makino (2009) timestep limiter with "
                     "wake-up: neighbours' steps differ by at most limiter_factor."),
    "limiter_factor": Param("int", 4, None, "Largest ratio of neighbours' steps (a power of "
                            "two).", rules=(Rule(lambda v, c: v >= 2 and v & (v - 1) == 0,
                                                 "a power of two >= 2"),)),
    "box": Param("list", None, "length", "Periodic box side lengths [Lx, Ly, Lz] (minimum "
                 "image; gas must lie in [0, L)); none: open boundaries.",
                 rules=(Rule(lambda v, c: v is None or (len(v) == 3 and min(v) > 0),
                             "three lengths > 0"),)),
    "init_u": Param("float", None, "specific_energy", "Internal energy given to gas whose u is "
                    "0 in the initial conditions (GADGET-2's InitGasTemp, converted).",
                    rules=(Rule(lambda v, c: v is None or v >= 0, ">= 0"),)),
    "min_u": Param("float", 0.0, "specific_energy", "Floor on u (GADGET-2's MinGasTemp).",
                   rules=(_ge(0),)),
}

_EXT_TYPES = ("none", "point_mass", "hernquist", "nfw", "isothermal")


def _ext_only(*types):
    """Rule: the key applies only to these external potential types."""
    return Rule(lambda v, c: c.sec["type"] in types,
                "only with type = " + " or ".join(f'"{t}"' for t in types),
                lambda c: f'type = "{c.sec["type"]}"')


def _ext_needs(doc, pred):
    return When(lambda c: pred(c.sec["type"], c.sec), doc)


_NFW_M200 = ("mass", "r200", "concentration")


def _ext_components_error(table, units) -> str | None:
    try:
        _external_components(table, units)
    except ConfigError as exc:
        return str(exc)
    return None


def _external_components(table: Mapping, units: UnitSystem) -> dict[str, dict]:
    """Resolve each sub-table [external.components.NAME] with the [external] schema (code
    units). Raises ConfigError naming external.components.NAME.key."""
    if not table:
        raise ConfigError("external.components: expected at least one sub-table "
                          "[external.components.NAME]", key="external.components",
                          value=table, expected="a sub-table")
    out = {}
    for name, sub in table.items():
        pre = f"external.components.{name}"
        if not isinstance(sub, Mapping):
            raise ConfigError(f"{pre} = {sub!r}: expected a table [{pre}]", key=pre, value=sub,
                              expected="a table")
        for k, why in (("components", "components do not nest"),
                       ("eta", "eta is shared by all components: set external.eta")):
            if k in sub:
                raise ConfigError(f"{pre}.{k}: not allowed in a component ({why})",
                                  key=f"{pre}.{k}", value=sub[k])
        if sub.get("type") in (None, "none"):
            kinds = ", ".join(repr(t) for t in _EXT_TYPES[1:])
            raise ConfigError(f"{pre}.type is required (one of {kinds})", key=f"{pre}.type",
                              value=sub.get("type"), expected=f"one of {kinds}")
        try:
            out[name] = _Resolver({"external": dict(sub)}, None, {}).section("external", {},
                                                                              units)
        except ConfigError as exc:
            key = pre + exc.key[len("external"):] if exc.key else pre
            msg = str(exc).removeprefix("config: ").replace("external.", pre + ".")
            raise ConfigError(msg, key=key, value=exc.value, expected=exc.expected) from None
    return out


EXTERNAL = {
    "type": Param("str", "none", None, "External potential (fixed, spherical about centre; see "
                  "docs/external.md): a Plummer-softened point mass, a Hernquist (1990) sphere, "
                  "an NFW (1997) halo, an isothermal sphere (singular or cored), or none. For "
                  "several, leave type out and give components.", choices=_EXT_TYPES),
    "centre": Param("list", None, "length", "Centre [x, y, z] (default: the origin).",
                    rules=(_ext_only(*_EXT_TYPES[1:]),
                           Rule(lambda v, c: len(v) == 3, "three coordinates"))),
    "mass": Param("float", None, "mass", "Point mass M, Hernquist total mass M, or NFW M200 "
                  "(the mass within r200).",
                  rules=(_ext_only("point_mass", "hernquist", "nfw"), _gt(0)),
                  required_if=_ext_needs("for point_mass and hernquist, and nfw without density",
                                         lambda t, s: t in ("point_mass", "hernquist") or
                                         (t == "nfw" and s["density"] is None))),
    "scale_radius": Param("float", None, "length", "Hernquist a, or NFW r_s (with density).",
                          rules=(_ext_only("hernquist", "nfw"), _gt(0),
                                 Rule(lambda v, c: c.sec["type"] != "nfw" or
                                      c.sec["density"] is not None,
                                      "for nfw only together with density (with r200 and "
                                      "concentration r_s = r200 / concentration)")),
                          required_if=_ext_needs("for hernquist, and nfw with density",
                                                 lambda t, s: t == "hernquist" or
                                                 (t == "nfw" and s["density"] is not None))),
    "r200": Param("float", None, "length", "NFW R200: the radius within which the mean density "
                  "is 200 rho_crit (r_s = r200 / concentration).",
                  rules=(_ext_only("nfw"), _gt(0)),
                  required_if=_ext_needs("for nfw without density",
                                         lambda t, s: t == "nfw" and s["density"] is None)),
    "concentration": Param("float", None, None, "NFW concentration c = r200 / r_s.",
                           rules=(_ext_only("nfw"), _gt(0)),
                           required_if=_ext_needs("for nfw without density",
                                                  lambda t, s: t == "nfw" and
                                                  s["density"] is None)),
    "density": Param("float", None, "density", "NFW characteristic density rho_s "
                     "(rho = rho_s / [x (1 + x)^2], x = r / r_s); the alternative to mass, r200 "
                     "and concentration.",
                     rules=(_ext_only("nfw"), _gt(0),
                            Rule(lambda v, c: not any(c.sec[k] is not None for k in _NFW_M200),
                                 "not together with mass, r200 or concentration"))),
    "softening": Param("float", None, "length", "Plummer softening eps: Phi(sqrt(r^2 + eps^2)) "
                       "(default 0).",
                       rules=(_ext_only("point_mass", "hernquist", "nfw"), _ge(0))),
    "v_c": Param("float", None, "velocity", "Isothermal circular velocity (the asymptotic one "
                 "when cored).", rules=(_ext_only("isothermal"), _gt(0)),
                 required_if=_ext_needs("for isothermal", lambda t, s: t == "isothermal")),
    "core_radius": Param("float", None, "length", "Isothermal core radius r_c: Phi = (v_c^2 / "
                         "2) ln((r^2 + r_c^2) / r_ref^2); 0 (default) is the singular sphere.",
                         rules=(_ext_only("isothermal"), _ge(0))),
    "r_ref": Param("float", None, "length", "Isothermal: radius where Phi = 0 (default "
                   "core_radius, or 1 code length when singular); shifts E_potential by a "
                   "constant.", rules=(_ext_only("isothermal"), _gt(0))),
    "eta": Param("float", 0.025, None, "External-potential timestep: dt = eta * 2 pi / Omega, "
                 "Omega^2 = |a_ext| / r (a fraction eta of the local circular orbital period; "
                 "SWIFT's timestep_mult).", rules=(_gt(0),)),
    "components": Param("table", None, None, "Several potentials, summed: sub-tables "
                        "[external.components.NAME], each with a type and that type's keys "
                        "(eta is shared).",
                        rules=(Rule(lambda v, c: c.sec["type"] == "none",
                                    "not together with type (give each component its type)",
                                    lambda c: f'type = "{c.sec["type"]}"'),
                               Rule(lambda v, c: _ext_components_error(v, c.units) is None,
                                    "sub-tables [external.components.NAME], each a valid "
                                    "[external] table with a type",
                                    lambda c: _ext_components_error(c.sec["components"],
                                                                    c.units)))),
}

TIMESTEPPING = {
    "t_begin": Param("float", 0.0, "time", "Start time."),
    "t_end": Param("float", REQUIRED, "time", "End time.",
                   rules=(Rule(lambda v, c: v > c.sec["t_begin"], "> t_begin",
                               lambda c: f"t_begin = {c.sec['t_begin']!r}"),)),
    "dt_max": Param("float", REQUIRED, "time", "Largest timestep; the top of the power-of-two "
                    "bins (GADGET's MaxSizeTimestep).", rules=(_gt(0),)),
    "max_bins": Param("int", 30, None, "Number of power-of-two bins below dt_max (the integer "
                      "timeline has 2**max_bins ticks per dt_max and is int64).",
                      rules=(_ge(1), _le(_MAX_BINS))),
    "dt_min": Param("float", Derived(lambda c: _smallest_bin(c), "dt_max * 2**-max_bins"),
                    "time", "Smallest allowed timestep (GADGET's MinSizeTimestep).",
                    rules=(
                        _gt(0),
                        Rule(lambda v, c: v <= c.sec["dt_max"], "<= dt_max",
                             lambda c: f"dt_max = {c.sec['dt_max']!r}"),
                        Rule(lambda v, c: v >= _smallest_bin(c) * (1 - _BIN_RTOL),
                             ">= dt_max * 2**-max_bins (the smallest bin)",
                             lambda c: f"smallest bin = {_smallest_bin(c)!r}"),
                    )),
    "eta": Param("float", 0.025, None, "Gravity timestep accuracy, dt = sqrt(2 eta eps / |a|) "
                 "(GADGET's ErrTolIntAccuracy).", rules=(_gt(0),)),
    "mode": Param("str", "block", None, "Individual power-of-two block timesteps, or one fixed "
                  "step for every particle.", choices=("block", "fixed")),
    "dt_fixed": Param("float", None, "time", "The step of mode = \"fixed\".",
                      rules=(_gt(0),),
                      required_if=When(lambda c: c.sec["mode"] == "fixed",
                                       "when mode = \"fixed\"")),
}

OUTPUT = {
    "dir": Param("str", "output", None, "Output folder (relative to the working directory; "
                 "the CLI's --output overrides it).", rules=(_NONEMPTY,)),
    "interval": Param("float", None, "time", "Time between snapshots, from first to t_end; "
                      "the alternative to times.",
                      rules=(
                          Rule(lambda v, c: "times" not in c.given or _echo_of_interval(c),
                               "not given together with output.times (give one of them)"),
                          _gt(0),
                          Rule(lambda v, c: _n_outputs(c) <= _MAX_OUTPUTS,
                               f"at most {_MAX_OUTPUTS} snapshots up to t_end",
                               lambda c: f"{_n_outputs(c)} snapshots"),
                      )),
    "first": Param("float", Derived(lambda c: _ts(c)["t_begin"] if c.sec["interval"] is not None
                                    else None, "t_begin (with interval)"),
                   "time", "Time of the first snapshot when interval is used.",
                   rules=(
                       Rule(lambda v, c: c.sec["interval"] is not None,
                            "only together with interval"),
                       Rule(lambda v, c: _ts(c)["t_begin"] <= v <= _ts(c)["t_end"],
                            "within [t_begin, t_end]",
                            lambda c: f"[t_begin, t_end] = [{_ts(c)['t_begin']!r}, "
                            f"{_ts(c)['t_end']!r}]"),
                   )),
    "times": Param("list", Derived(_output_times, "from interval, else [t_begin, t_end]"),
                   "time", "Snapshot times (a list). After loading it always holds the resolved "
                   "list, also when interval is used.",
                   rules=(
                       Rule(lambda v, c: all(b > a for a, b in zip(v, v[1:])),
                            "strictly increasing times"),
                       Rule(lambda v, c: all(_ts(c)["t_begin"] <= t <= _ts(c)["t_end"]
                                             for t in v),
                            "every time within [t_begin, t_end]",
                            lambda c: f"[t_begin, t_end] = [{_ts(c)['t_begin']!r}, "
                            f"{_ts(c)['t_end']!r}]"),
                   )),
    "snapshot_base": Param("str", "snapshot", None, "Snapshot file stem: DIR/BASE_NNN.hdf5 "
                           "(GADGET's SnapshotFileBase).",
                           rules=(_NONEMPTY, Rule(lambda v, c: "/" not in v and "\\" not in v,
                                                  "a file name without a folder"))),
    "diagnostics_every": Param("int", 1, None, "Write a diagnostics.csv row every this many "
                               "steps.", rules=(_ge(1),)),
    "checkpoint_interval_s": Param("float", 3600.0, None, "Wall-clock seconds between restart "
                                   "files DIR/restart/checkpoint.hdf5 (written at the next "
                                   "synchronised time), also written at the end and on "
                                   "SIGTERM/SIGINT; 0: only on SIGTERM/SIGINT. See "
                                   "docs/restarts.md.", rules=(_ge(0),)),
}

SCHEMA: dict[str, dict[str, Param]] = {
    "run": RUN,
    "units": UNITS,
    "ics": ICS,
    "gravity": GRAVITY,
    "hydro": HYDRO,
    "external": EXTERNAL,
    "sinks": SINKS,
    "cosmology": COSMOLOGY,
    "timestepping": TIMESTEPPING,
    "output": OUTPUT,
}

SECTION_DOCS: dict[str, str] = {
    "run": "Identity and resources of the run.",
    "units": "The code's unit system (GADGET's convention: a length, a mass and a velocity "
             "unit; time = length / velocity). Leave it out for a dimensionless run with G = 1. "
             "See treesph.units.UnitSystem.",
    "ics": "Initial conditions.",
    "gravity": "Self-gravity: tree (monopole + quadrupole) or direct summation.",
    "hydro": "SPH (GADGET-2's entropy formulation with grad-h terms; Monaghan viscosity with "
             "the Balsara switch; Saitoh & Makino limiter). See docs/hydro.md.",
    "external": "A fixed external potential acting on every particle (point mass, Hernquist, "
                "NFW, isothermal, or a sum of them as [external.components.NAME] sub-tables); "
                "its potential energy sum m Phi is in E_potential. See docs/external.md.",
    "sinks": "Sink particles (type 5): point masses that accrete gas (Bate, Bonnell & Price "
             "1995), taking its mass, momentum and angular momentum; sinks take the smallest "
             "step of all. See docs/sinks.md.",
    "cosmology": "Comoving integration in an expanding background (GADGET-2's variables and "
                 "drift/kick factors; H(a) from Omega0, OmegaLambda and the curvature). See "
                 "docs/cosmology.md.",
    "timestepping": "KDK leapfrog on power-of-two block timesteps (GADGET-2).",
    "output": "Snapshots and diagnostics. Give either times, or interval (and optionally "
              "first); with neither, snapshots are written at t_begin and t_end.",
}


# ---------------------------------------------------------------------------------------------
# Resolution
# ---------------------------------------------------------------------------------------------

_TYPE_WORDS = {
    "str": "a string",
    "path": "a path (string)",
    "int": "an integer",
    "float": "a number",
    "bool": "true or false",
    "table": "a table",
    "list": "a list of numbers",
}


def _is_real(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))


def _same(given, converted) -> bool:
    """Whether a given value already equals its code-unit conversion (a plain number)."""
    if isinstance(given, (list, tuple)):
        return len(given) == len(converted) and all(map(_same, given, converted))
    return _is_real(given) and given == converted


def _suggest(word: str, options) -> str:
    """"; did you mean 'theta'?" for the closest option, or "." when none is close."""
    close = difflib.get_close_matches(str(word), [str(o) for o in options], n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else "."


class _Resolver:
    def __init__(self, raw: dict, source: Path | None, overridden: dict[str, str]):
        self.raw = raw
        self.source = source
        self.overridden = overridden  # "section.key" -> the --set text that gave it

    # -- errors -------------------------------------------------------------------------------
    def where(self, key: str | None) -> str:
        if key is not None:
            for k, text in self.overridden.items():
                if key == k or key.startswith(k + ".") or k.startswith(key + "."):
                    return f"--set {text}"
        return str(self.source) if self.source is not None else "config"

    def fail(self, key: str, value: Any, expected: str, code_value: Any = None) -> ConfigError:
        shown = repr(value)
        if code_value is not None and not _same(value, code_value):
            shown += f" (= {code_value!r} in code units)"
        return ConfigError(f"{self.where(key)}: {key} = {shown}: expected {expected}",
                           key=key, value=value, expected=expected)

    # -- values -------------------------------------------------------------------------------
    def _dimensional(self, key, value, p: Param, units: UnitSystem) -> float:
        word = f"a {p.dimension} (a number in code units"
        word += ")" if units.is_dimensionless else f" or a quantity string like {_example(p)})"
        if not (_is_real(value) or isinstance(value, str) or _is_quantity(value)):
            raise self.fail(key, value, word)
        try:
            out = units.to_code(value, p.dimension)
        except (ValueError, TypeError) as exc:
            raise self.fail(key, value, f"{word}; {str(exc).removeprefix('to_code: ')}") \
                from None
        if not isinstance(out, float):
            raise self.fail(key, value, f"{word}, a scalar")
        return out

    def coerce(self, key: str, value: Any, p: Param, units: UnitSystem):
        t = p.type
        if t == "table":
            if not isinstance(value, Mapping):
                raise self.fail(key, value, _TYPE_WORDS[t])
            return copy.deepcopy(dict(value))
        if t == "list":
            if isinstance(value, (str, bytes, Mapping)) or not hasattr(value, "__iter__"):
                raise self.fail(key, value, _TYPE_WORDS[t])
            items = list(value)
            return [self.coerce(f"{key}[{i}]", x, Param("float", dimension=p.dimension), units)
                    for i, x in enumerate(items)]
        if t == "float":
            if p.dimension is not None:
                out = self._dimensional(key, value, p, units)
            elif _is_real(value):
                out = float(value)
            else:
                raise self.fail(key, value, _TYPE_WORDS[t])
            if not math.isfinite(out):
                raise self.fail(key, value, "a finite number")
            return out
        if t == "int":
            if not isinstance(value, numbers.Integral) or isinstance(value, (bool, np.bool_)):
                raise self.fail(key, value, _TYPE_WORDS[t])
            return int(value)
        if t == "bool":
            if not isinstance(value, (bool, np.bool_)):
                raise self.fail(key, value, _TYPE_WORDS[t])
            return bool(value)
        if t in ("str", "path"):
            if t == "path" and isinstance(value, os.PathLike):
                value = os.fspath(value)
            if not isinstance(value, str):
                raise self.fail(key, value, _TYPE_WORDS[t])
            if p.choices is not None and value not in p.choices:
                allowed = ", ".join(repr(c) for c in p.choices)
                close = _suggest(value, p.choices)
                raise self.fail(key, value, f"one of {allowed}{close if close != '.' else ''}")
            if t == "path":
                path = Path(value).expanduser()
                if not path.is_absolute() and self.source is not None:
                    path = self.source.parent / path
                return str(path)
            return value
        raise AssertionError(f"schema: unknown type {t!r} for {key}")  # a schema bug

    # -- sections -----------------------------------------------------------------------------
    def check_top_level(self):
        for name, table in self.raw.items():
            if name in SCHEMA:
                if not isinstance(table, Mapping):
                    raise self.fail(name, table, f"a table [{name}]")
                continue
            home = [s for s, params in SCHEMA.items() if name in params]
            if home and not isinstance(table, Mapping):
                msg = f"{self.where(name)}: key {name!r} is outside any section; it belongs in " \
                      f"[{home[0]}]"
            else:
                msg = (f"{self.where(name)}: unknown section [{name}]{_suggest(name, SCHEMA)} "
                       f"Valid sections: {', '.join(SCHEMA)}")
            raise ConfigError(msg, key=name, value=table, expected=f"one of {', '.join(SCHEMA)}")

    def section(self, name: str, cfg: dict, units: UnitSystem) -> dict:
        params = SCHEMA[name]
        table = self.raw.get(name, {})
        for key in table:
            if key not in params:
                full = f"{name}.{key}"
                home = [s for s, ps in SCHEMA.items() if key in ps and s != name]
                hint = _suggest(key, params)
                if home:
                    hint = hint.rstrip(".") + f" ({key!r} is a key of [{home[0]}])."
                raise ConfigError(
                    f"{self.where(full)}: unknown key {full!r}{hint} Valid keys in [{name}]: "
                    f"{', '.join(params)}",
                    key=full, value=table[key], expected=f"one of {', '.join(params)}")
        given = frozenset(k for k, v in table.items() if v is not None)
        sec: dict[str, Any] = {}
        derived = []
        for key, p in params.items():
            full = f"{name}.{key}"
            if key in given:
                sec[key] = self.coerce(full, table[key], p, units)
            elif p.default is REQUIRED:
                raise ConfigError(
                    f"{self.where(full)}: {full} is required ({_describe(p)})",
                    key=full, value=None, expected=_describe(p))
            elif isinstance(p.default, Derived):
                sec[key] = None
                derived.append(key)
            else:
                sec[key] = copy.deepcopy(p.default)
        ctx = _Ctx(sec=sec, cfg=cfg, given=given, units=units)
        for key in derived:
            sec[key] = params[key].default.fn(ctx)
        for key, p in params.items():
            full = f"{name}.{key}"
            if sec[key] is None:
                if p.required_if is not None and p.required_if.pred(ctx):
                    raise ConfigError(
                        f"{self.where(full)}: {full} is required {p.required_if.doc} "
                        f"({_describe(p)})",
                        key=full, value=None, expected=_describe(p))
                continue
            for rule in p.rules:
                if not rule.pred(sec[key], ctx):
                    expected = rule.doc
                    if rule.explain is not None:
                        expected += f" ({rule.explain(ctx)})"
                    if key in given:
                        raise self.fail(full, table[key], expected,
                                        sec[key] if p.dimension else None)
                    raise self.fail(full, sec[key], expected)
        return sec

    def units(self) -> tuple[dict, UnitSystem]:
        sec = self.section("units", {}, UnitSystem())
        try:
            us = UnitSystem(sec["length"], sec["mass"], sec["velocity"], G=sec["G"])
        except ValueError as exc:
            # UnitSystem's messages start "UnitSystem <field>: ..." when one field is at fault.
            text = str(exc)
            field = text.split(":", 1)[0].removeprefix("UnitSystem").strip()
            if field in UNITS:
                key, value = f"units.{field}", sec[field]
                head = f"{key} = {value!r}"
                text = text.split(":", 1)[1].strip()
            else:
                key = "units"
                value = {k: v for k, v in sec.items() if v is not None}
                head = f"[units] {value}"
            raise ConfigError(f"{self.where(key)}: {head}: {text}", key=key, value=value,
                              expected=text) from None
        return sec, us


def _is_quantity(v) -> bool:
    try:
        import astropy.units as u
    except ImportError:  # pragma: no cover - astropy is a hard dependency
        return False
    return isinstance(v, u.Quantity)


_EXAMPLES = {"length": "'1.5 kpc'", "time": "'10 Myr'", "mass": "'1e10 Msun'",
             "velocity": "'200 km/s'"}


def _example(p: Param) -> str:
    return _EXAMPLES.get(p.dimension, "'1.5 kpc'")


def _describe(p: Param) -> str:
    if p.choices is not None:
        return "one of " + ", ".join(repr(c) for c in p.choices)
    if p.dimension is not None:
        what = f"a {p.dimension}" if p.type != "list" else f"a list of {p.dimension}s"
        return f"{what}: a number in code units or a quantity string like {_example(p)}"
    return _TYPE_WORDS[p.type]


# ---------------------------------------------------------------------------------------------
# Config
# ---------------------------------------------------------------------------------------------

class ConfigSection(Mapping):
    """Read-only view of one resolved section: ``cfg.gravity.theta`` or ``cfg.gravity["theta"]``.
    Lists and tables come back as copies, so the config cannot be changed through them."""

    __slots__ = ("_name", "_values")

    def __init__(self, name: str, values: dict):
        object.__setattr__(self, "_name", name)
        object.__setattr__(self, "_values", values)

    def __getitem__(self, key):
        return copy.deepcopy(self._values[key])

    def __iter__(self):
        return iter(self._values)

    def __len__(self):
        return len(self._values)

    def __getattr__(self, key):
        if key.startswith("_"):  # copy/pickle probe before the slots are set
            raise AttributeError(key)
        try:
            return self[key]
        except KeyError:
            raise AttributeError(
                f"[{self._name}] has no key {key!r}{_suggest(key, self._values)}") from None

    def __setattr__(self, key, value):
        raise AttributeError("Config sections are read-only; use overrides to change a value")

    def __reduce__(self):
        return (ConfigSection, (self._name, self._values))

    def __repr__(self):
        return f"ConfigSection({self._name!r}, {self._values!r})"


class Config:
    """A resolved, validated run configuration (values in code units).

    Attributes: one ``ConfigSection`` per schema section (``cfg.gravity.theta``), ``units``
    (the run's UnitSystem; the [units] section's values are ``cfg.section("units")``), ``raw``
    (the input as given, after overrides), ``source`` (the file's Path, or None), ``overrides``.
    """

    def __init__(self, sections: dict, units: UnitSystem, raw: dict, source: Path | None,
                 overrides: tuple[str, ...]):
        self._sections = sections
        self.units = units
        self.raw = raw
        self.source = source
        self.overrides = overrides

    def __getattr__(self, name):
        sections = self.__dict__.get("_sections", {})
        if name in sections:
            return ConfigSection(name, sections[name])
        raise AttributeError(f"Config has no section {name!r}{_suggest(name, sections)}")

    def section(self, name: str) -> ConfigSection:
        if name not in self._sections:
            raise KeyError(f"no section {name!r}{_suggest(name, self._sections)}")
        return ConfigSection(name, self._sections[name])

    def to_dict(self) -> dict:
        """Resolved values in code units, as plain Python types (for snapshots and hashing).
        [units] holds the unit strings and the resolved G; ``load_config(cfg.to_dict())``
        gives an equal Config."""
        out = copy.deepcopy(self._sections)
        spec = self.units.to_dict()
        out["units"] = {k: spec[k] for k in ("length", "mass", "velocity", "G")}
        return out

    def __eq__(self, other):
        if not isinstance(other, Config):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    def __repr__(self):
        src = f"{str(self.source)!r}" if self.source is not None else "dict"
        return f"<Config from {src}: {', '.join(self._sections)}>"


# ---------------------------------------------------------------------------------------------
# Loading
# ---------------------------------------------------------------------------------------------

def _parse_override_value(text: str):
    """A TOML value (1, 0.5, true, "x", [1, 2], {a = 1}); anything else is a plain string."""
    try:
        doc = _toml.loads(f"v = {text}")
    except _toml.TOMLDecodeError:
        return text
    if set(doc) != {"v"}:
        return text
    return doc["v"]


def _apply_override(raw: dict, text: str, source) -> str:
    where = f"--set {text}"
    lhs, sep, rhs = text.partition("=")
    parts = [s.strip() for s in lhs.split(".")]
    if not sep or len(parts) < 2 or not all(parts):
        raise ConfigError(f"{where}: expected section.key=value", key=None, value=text,
                          expected="section.key=value")
    section, key = parts[0], parts[1]
    value = _parse_override_value(rhs.strip())
    p = SCHEMA.get(section, {}).get(key)
    if p is not None and p.type in ("str", "path") and len(parts) == 2 and \
            not isinstance(value, str):
        value = rhs.strip()  # a string key takes the text as it is: run.name=123 is "123"
    node = raw
    for i, part in enumerate(parts[:-1]):
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            dotted = ".".join(parts[: i + 1])
            raise ConfigError(f"{where}: {dotted} is not a table", key=dotted, value=child,
                              expected="a table")
        node = child
    node[parts[-1]] = value
    return ".".join(parts)


def _to_plain_dict(d: Mapping) -> dict:
    return {k: (_to_plain_dict(v) if isinstance(v, Mapping) else copy.deepcopy(v))
            for k, v in d.items()}


def load_config(path_or_dict, overrides: Sequence[str] = ()) -> Config:
    """Read, override, validate and convert a run configuration.

    path_or_dict: a TOML file path, or a mapping of sections (values may also be astropy
        Quantities; None means "not given").
    overrides: "section.key=value" strings (the CLI's --set); the value is parsed as a TOML
        value, falling back to a plain string ("10 kpc"). "ics.params.N=1000" sets a sub-table.

    Raises FileNotFoundError for a missing file and ConfigError (a ValueError) for anything
    invalid, naming the section.key, the value and what was expected.
    """
    if isinstance(overrides, str):
        overrides = (overrides,)
    overrides = tuple(overrides)
    if isinstance(path_or_dict, Mapping):
        source = None
        raw = _to_plain_dict(path_or_dict)
    else:
        source = Path(os.fspath(path_or_dict))
        if not source.is_file():
            raise FileNotFoundError(2, "parameter file not found", str(source))
        try:
            with open(source, "rb") as fh:
                raw = _toml.load(fh)
        except _toml.TOMLDecodeError as exc:
            raise ConfigError(f"{source}: TOML syntax error: {exc}", key=None, value=None,
                              expected="valid TOML") from None
    overridden: dict[str, str] = {}
    for text in overrides:
        overridden[_apply_override(raw, text, source)] = text

    res = _Resolver(raw, source, overridden)
    res.check_top_level()
    units_sec, units = res.units()
    resolved: dict[str, dict] = {"units": units_sec}
    for name in SCHEMA:
        if name != "units":
            resolved[name] = res.section(name, resolved, units)
    return Config(resolved, units, raw, source, overrides)


# ---------------------------------------------------------------------------------------------
# Reference documentation
# ---------------------------------------------------------------------------------------------

_INTRO = """\
# Parameter files

<!-- Generated by `python -m treesph.config > docs/parameters.md` from the schema in
treesph/config.py; tests/test_config.py fails when this file is out of date. -->

A run is described by a [TOML](https://toml.io) file, one table per section:

```toml
[units]                 # leave out for a dimensionless run with G = 1
length = "1 kpc"
mass = "1e10 Msun"
velocity = "1 km/s"

[ics]
type = "plummer"
[ics.params]            # the generator's keyword arguments, kept as given;
n = 10000               # the generator checks and converts them

[gravity]
softening = "10 pc"     # converted to code units (0.01 here)
theta = 0.6

[timestepping]
t_end = "1 Gyr"
dt_max = 0.01           # a plain number is in code units

[output]
interval = "100 Myr"
```

`treesph run run.toml --set gravity.theta=0.7 --set output.dir=out2` overrides single values;
the value is read as a TOML value (`0.7`, `true`, `[1, 2]`) and otherwise as a string
(`"10 kpc"`).

**Units.** Keys with a unit column are converted to code units when the file is loaded: a
number is taken as already in code units, a string such as `"10 kpc"` or `"1 Gyr"` is
converted with the run's [units] (astropy unit names; `Msun` works). In a dimensionless run
(no [units]) such strings are an error. The code's time unit is length / velocity
({t_gyr:.4f} Gyr for kpc and km/s), and G in code units follows from `astropy.constants.G`,
G_code = G M T^2 / L^3 ({g_gadget:.1f} for 1 kpc, 1e10 Msun, 1 km/s with astropy's CODATA
constants; GADGET-2's older constants give its documented 43007.1). With two of the three units
and an explicit G the third unit is derived (e.g. N-body units: G = 1, 1 pc, 1e5 Msun).

**Checks.** Unknown sections and keys are errors (with the closest valid name suggested), as are
wrong types (an integer is accepted for a number, `true` never is), values out of range, missing
required keys and values outside an enum; each message names `section.key`, the value and
what was expected.

After loading, `cfg.to_dict()` holds every value resolved (defaults filled in, code units) and
is what snapshots echo.
"""


def _fmt_default(p: Param) -> str:
    d = p.default
    if d is REQUIRED:
        return "**required**"
    if isinstance(d, Derived):
        return d.doc
    if d is None:
        return f"required {p.required_if.doc}" if p.required_if is not None else "unset"
    if isinstance(d, bool):
        return "true" if d else "false"
    if isinstance(d, str):
        return f'"{d}"'
    if isinstance(d, dict):
        return "{}" if not d else repr(d)
    return repr(d)


def _fmt_type(p: Param) -> str:
    if p.choices is not None:
        return "enum"
    return {"list": "list of float"}.get(p.type, p.type)


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def schema_markdown() -> str:
    """The parameter reference (docs/parameters.md): prose, then one table per section."""
    import astropy.units as u

    gadget = UnitSystem("1 kpc", "1e10 Msun", "1 km/s")
    lines = [_INTRO.format(t_gyr=gadget.to_quantity(1.0, "time").to_value(u.Gyr),
                           g_gadget=gadget.G)]
    for name, params in SCHEMA.items():
        lines.append(f"## [{name}]\n")
        if SECTION_DOCS.get(name):
            lines.append(SECTION_DOCS[name] + "\n")
        lines.append("| Key | Type | Default | Unit | Allowed | Description |")
        lines.append("|---|---|---|---|---|---|")
        for key, p in params.items():
            allowed = [f'"{c}"' for c in p.choices] if p.choices else []
            allowed += [r.doc for r in p.rules]
            cells = [
                f"`{key}`",
                _fmt_type(p),
                _fmt_default(p),
                p.dimension or "",
                ", ".join(allowed) if p.choices else "; ".join(allowed),
                p.doc,
            ]
            lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
        lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    print(schema_markdown(), end="")
