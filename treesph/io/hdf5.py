"""GADGET-style HDF5 snapshots: write, read, summarise.

The layout is the one GADGET-2/3/4, SWIFT, GIZMO and AREPO agree on (Springel 2005, GADGET-2
user guide, section 6.5; SWIFT's and GADGET-4's documentation for the unit metadata): a
``Header`` group of attributes, one group ``PartTypeN`` per particle type present (0 gas,
1 halo, 2 disc, 3 bulge, 4 stars, 5 sinks) holding ``Coordinates``, ``Velocities``,
``ParticleIDs``, ``Masses`` and, for gas, ``InternalEnergy``, ``Density`` and
``SmoothingLength`` (the kernel *support radius*, GADGET's convention), plus a ``Units`` and a
``Parameters`` group. Every dataset carries its dimensions three ways, so that each family of
readers finds the ones it looks for:

- SWIFT (swiftsimio): ``U_L exponent``, ``U_M exponent``, ``U_t exponent``, ``U_I exponent``,
  ``U_T exponent``, ``a-scale exponent``, ``h-scale exponent`` (1-element arrays), and the
  ``Conversion factor to ...`` attributes;
- GADGET-4 / AREPO: ``length_scaling``, ``mass_scaling``, ``velocity_scaling``, ``a_scaling``,
  ``h_scaling``, ``to_cgs``;
- EAGLE / OWLS, which is what pynbody's GadgetHDF reader parses for units: ``VarDescription``
  (e.g. ``"... [U_M U_L^-3 ]"``), ``CGSConversionFactor``, ``aexp-scale-exponent``,
  ``h-scale-exponent``.

treesph writes every array in its code units, which carry neither a nor h, so all a- and
h-exponents written are 0. No ``Constants``, ``Config``, ``Policy`` or ``Code`` entries are
written: yt and pynbody use them to pick the OWLS/EAGLE, AREPO and SWIFT readers.

The ``Units`` group holds SWIFT's five attributes (1-element arrays) *and* GADGET's names
(UnitLength_in_cm, ...): pynbody reads its units from ``Units/UnitVelocity_in_cm_per_s`` etc.
and ignores the file's units without them. swiftsimio accepts only SWIFT's five names there
(and 1-element Header attributes), so it needs the SWIFT-flavoured copy described in
docs/snapshots.md.

Writes are atomic (:mod:`treesph.io.atomic`): the file is built as ``<path>.tmp-<pid>``,
fsynced and renamed over ``path`` with ``os.replace``; on any error the temporary file is
removed and an existing snapshot at ``path`` is left as it was. While it is written the file
carries a ``treesph_unfinished_write`` root attribute, removed last, so a half file that was
copied or renamed is still refused. Every dataset has HDF5's Fletcher-32 checksum, and a root
``treesph_manifest`` attribute records dtype, shape and CRC-32 of every dataset and of every
object's attributes, which :func:`read_snapshot` verifies.

Reading accepts single and multi-file snapshots (a folder, a base name or any file of the
set) and checks every value (docs/snapshots.md, "Reading: what is checked"): each problem is
a :class:`SnapshotError` naming the file, the dataset and the fault.
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
import zlib
from collections.abc import Mapping
from fractions import Fraction
from typing import Any

import h5py
import numpy as np
import astropy.units as u

from ..particles import PARTICLE_TYPES, Particles
from .atomic import atomic_output

__all__ = [
    "write_snapshot", "read_snapshot", "read_snapshot_units", "Snapshot", "ParticleType",
    "snapshot_summary", "SnapshotError",
]

_log = logging.getLogger("treesph.io")


class SnapshotError(ValueError):
    """A file that cannot be read as a snapshot. The message names the file, the block (HDF5
    dataset or binary record) and the problem."""


_NTYPES = 6
_UNIT_KEYS = ("UnitLength_in_cm", "UnitMass_in_g", "UnitVelocity_in_cm_per_s", "UnitTime_in_s")
# UnitTime_in_s must equal UnitLength_in_cm / UnitVelocity_in_cm_per_s (GADGET's definition);
# 1e-9 relative allows for a value printed with ~10 digits, and catches any real mismatch.
_UNIT_TIME_RTOL = 1e-9
_GYR_IN_S = float((1.0 * u.Gyr).to_value(u.s))  # Julian Gyr, the same as pynbody's

# Dimensions as exponents (length, mass, time) of the code base units; velocity = L/t.
_DIMS: dict[str, tuple[Fraction, Fraction, Fraction]] = {}


def _d(l, m, t):
    return (Fraction(l), Fraction(m), Fraction(t))


_DIMS.update({
    "Coordinates": _d(1, 0, 0),
    "Velocities": _d(1, 0, -1),
    "Masses": _d(0, 1, 0),
    "ParticleIDs": _d(0, 0, 0),
    "InternalEnergy": _d(2, 0, -2),
    "Density": _d(-3, 1, 0),
    "SmoothingLength": _d(1, 0, 0),
    "Pressure": _d(-1, 1, -2),
    "Acceleration": _d(1, 0, -2),
    "Potential": _d(2, 0, -2),
    "Softenings": _d(1, 0, 0),
})

_DESCRIPTIONS = {
    "Coordinates": "Particle positions",
    "Velocities": "Particle velocities",
    "Masses": "Particle masses",
    "ParticleIDs": "Unique particle identifiers",
    "InternalEnergy": "Specific internal energy",
    "Density": "SPH density",
    "SmoothingLength": "SPH kernel support radius H (GADGET convention: W = 0 for r > H)",
    "Pressure": "Pressure",
    "Entropy": "Entropic function A = P / rho^gamma",
    "Acceleration": "Total acceleration",
    "Potential": "Specific gravitational potential",
    "Softenings": "Plummer-equivalent gravitational softening length",
}

_STANDARD = ("Coordinates", "Velocities", "ParticleIDs", "Masses")
_GAS_STANDARD = ("InternalEnergy", "Density", "SmoothingLength")
_EXTRA_TAG = "treesph extra"  # attribute marking a dataset that came from Particles.extra


def _entropy_dims(gamma: float):
    g = Fraction(gamma).limit_denominator(1000)
    return (3 * g - 1, 1 - g, Fraction(-2))


# --------------------------------------------------------------------------------------------
# units
# --------------------------------------------------------------------------------------------

def _resolve_units(units) -> tuple[dict[str, float], bool, float | None]:
    """units=None | object with gadget_header() | dict -> (cgs numbers, dimensionless, G)."""
    if units is None:
        return {k: 1.0 for k in _UNIT_KEYS}, True, None
    if hasattr(units, "gadget_header"):
        hdr = dict(units.gadget_header())
        dimless = getattr(units, "is_dimensionless", False)
        dimless = bool(dimless() if callable(dimless) else dimless)
        dimless = dimless or bool(int(hdr.get("UnitsAreDimensionless", 0)))
    elif isinstance(units, Mapping):
        hdr = dict(units)
        dimless = bool(int(hdr.get("UnitsAreDimensionless", 0)))
    else:
        raise ValueError(
            "write_snapshot: units must be None (dimensionless), a UnitSystem (anything with "
            f"gadget_header()) or a dict of GADGET's cgs unit numbers; got {units!r}"
        )
    G = hdr.get("GravityConstantInternal")
    G = None if G is None else _positive_float(G, "units['GravityConstantInternal']")
    if dimless:
        return {k: 1.0 for k in _UNIT_KEYS}, True, G
    out = {}
    for key in _UNIT_KEYS[:3]:
        if key not in hdr:
            raise ValueError(f"write_snapshot: units lack {key!r} (got keys {sorted(hdr)})")
        out[key] = _positive_float(hdr[key], f"units[{key!r}]")
    t_expected = out["UnitLength_in_cm"] / out["UnitVelocity_in_cm_per_s"]
    if "UnitTime_in_s" in hdr:
        t = _positive_float(hdr["UnitTime_in_s"], "units['UnitTime_in_s']")
        if abs(t - t_expected) > _UNIT_TIME_RTOL * t_expected:
            raise ValueError(
                f"write_snapshot: units['UnitTime_in_s'] = {t!r} is not UnitLength_in_cm / "
                f"UnitVelocity_in_cm_per_s = {t_expected!r}"
            )
    out["UnitTime_in_s"] = t_expected
    return out, dimless, G


def _positive_float(value, what: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"write_snapshot: {what} must be a number, got {value!r}") from None
    if not (math.isfinite(x) and x > 0.0):
        raise ValueError(f"write_snapshot: {what} must be finite and > 0, got {value!r}")
    return x


def _finite_float(value, what: str, *, minimum: float | None = None, strict=False) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"write_snapshot: {what} must be a number, got {value!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"write_snapshot: {what} must be finite, got {value!r}")
    if minimum is not None and (x <= minimum if strict else x < minimum):
        op = ">" if strict else ">="
        raise ValueError(f"write_snapshot: {what} must be {op} {minimum}, got {value!r}")
    return x


def _cgs_factor(dims, cgs: dict[str, float]) -> float:
    l, m, t = dims
    return (cgs["UnitLength_in_cm"] ** float(l) * cgs["UnitMass_in_g"] ** float(m)
            * cgs["UnitTime_in_s"] ** float(t))


def _fmt_pow(x: Fraction) -> str:
    return str(int(x)) if x.denominator == 1 else f"{float(x):.6f}"


def _var_description(name: str, dims) -> str:
    """EAGLE-style description that pynbody parses: unit tokens U_L, U_M, U_V with ^power.

    Expressed in (length, mass, velocity) so that no token collides with pynbody's 'U_T'
    (its time) or SWIFT's U_T (temperature). Each powered token is followed by a space:
    pynbody reads the power up to the next blank."""
    l, m, t = dims
    lv, mv, vv = l + t, m, -t  # L^l M^m t^t = L^(l+t) M^m V^(-t)
    toks = []
    for tok, p in (("U_M", mv), ("U_L", lv), ("U_V", vv)):
        if p == 0:
            continue
        toks.append(tok if p == 1 else f"{tok}^{_fmt_pow(p)}")
    desc = _DESCRIPTIONS.get(name, name)
    return f"{desc} [{' '.join(toks)} ]" if toks else f"{desc} [dimensionless]"


def _unit_attrs(name: str, dims, cgs: dict[str, float], dimless: bool, is_id=False) -> dict:
    """The per-dataset unit attributes (SWIFT, GADGET-4/AREPO and EAGLE flavours)."""
    if dims is None:
        dims = _d(0, 0, 0)
    l, m, t = dims
    factor = 1.0 if dimless else _cgs_factor(dims, cgs)
    one = lambda x: np.array([float(x)], dtype=np.float64)  # noqa: E731 (SWIFT: 1-element)
    expr = " ".join(
        f"{tok}^{_fmt_pow(p)}" if p != 1 else tok
        for tok, p in (("U_L", l), ("U_M", m), ("U_t", t)) if p != 0
    ) or "dimensionless"
    attrs = {
        # SWIFT / swiftsimio
        "U_L exponent": one(l), "U_M exponent": one(m), "U_t exponent": one(t),
        "U_I exponent": one(0), "U_T exponent": one(0),
        "a-scale exponent": one(0), "h-scale exponent": one(0),
        "Conversion factor to CGS (not including cosmological corrections)": one(factor),
        "Conversion factor to physical CGS (including cosmological corrections)": one(factor),
        "Expression for physical CGS units": expr,
        "Description": _DESCRIPTIONS.get(name, name),
        # GADGET-4 / AREPO
        "length_scaling": float(l + t), "mass_scaling": float(m), "velocity_scaling": float(-t),
        "a_scaling": 0.0, "h_scaling": 0.0, "to_cgs": 0.0 if is_id else factor,
        # EAGLE / OWLS: what pynbody's GadgetHDFSnap parses for units
        "VarDescription": _var_description(name, dims),
        "CGSConversionFactor": factor,
        "aexp-scale-exponent": 0.0,
        "h-scale-exponent": 0.0,
    }
    return attrs


# --------------------------------------------------------------------------------------------
# parameters
# --------------------------------------------------------------------------------------------

def _flatten(d: Mapping, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _attr_value(v):
    """A parameter value -> something h5py stores as an attribute."""
    if v is None:
        return "None"
    if isinstance(v, u.Quantity):
        return f"{v.value!r} {v.unit.to_string()}" if v.isscalar else str(v)
    if isinstance(v, (bool, np.bool_)):
        return np.bool_(v)
    if isinstance(v, (int, np.integer)):
        return np.int64(v)
    if isinstance(v, (float, np.floating)):
        return np.float64(v)
    if isinstance(v, str):
        return v
    if isinstance(v, os.PathLike):
        return os.fspath(v)
    if isinstance(v, (list, tuple, np.ndarray)):
        arr = np.asarray(v)
        if arr.dtype.kind in "biuf" and arr.size:
            return arr
        if arr.dtype.kind in "US" and arr.size:
            return np.array([str(x) for x in arr.ravel()], dtype=h5py.string_dtype())
        return repr(list(v)) if not isinstance(v, np.ndarray) else repr(v.tolist())
    return str(v)


# --------------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------------

def write_snapshot(
    path,
    particles: Particles,
    *,
    time: float,
    units=None,
    parameters: dict | None = None,
    redshift: float = 0.0,
    box_size: float = 0.0,
    omega0: float = 0.0,
    omega_lambda: float = 0.0,
    hubble_param: float = 1.0,
    extra_gas_fields: dict | None = None,
    acceleration=None,
    potential=None,
    extra_type_fields: dict | None = None,
) -> str:
    """Write ``particles`` as a GADGET-style HDF5 snapshot at ``path`` (atomically).

    Parameters
    ----------
    path : str or PathLike
        Output file (GADGET's naming is ``snapshot_NNN.hdf5``). Its directory must exist.
    particles : Particles
        Code-unit particle data. Within each type, particles are written sorted by id.
    time : float
        ``Header/Time`` in code units (the scale factor for comoving runs, as in GADGET).
    units : None, UnitSystem, or dict
        None: dimensionless (all unit numbers 1, ``UnitsAreDimensionless = 1``). Otherwise
        anything with ``gadget_header()``, or a dict with ``UnitLength_in_cm``,
        ``UnitMass_in_g``, ``UnitVelocity_in_cm_per_s`` (``UnitTime_in_s`` optional, checked).
    parameters : dict, optional
        Resolved run parameters, echoed into the ``Parameters`` group as flattened
        ``"section.key"`` attributes.
    redshift, box_size, omega0, omega_lambda, hubble_param : float
        Header values; ``box_size = 0`` means an isolated (non-periodic) run.
    extra_gas_fields : dict, optional
        ``name -> array`` written into ``PartType0`` (e.g. ``Entropy``, ``Pressure``), each of
        length N (indexed like ``particles``) or N_gas (the gas particles in their order in
        ``particles``). ``name -> (array, (l, m, t))`` gives its dimensions as exponents of
        the code length, mass and time units; known names (Entropy, Pressure, ...) need none,
        unknown ones without dimensions are written as dimensionless.
    acceleration : (N, 3) array, optional
        Written as ``Acceleration`` for every type.
    potential : (N,) array, optional
        Written as ``Potential`` for every type.
    extra_type_fields : dict, optional
        ``{ptype (1..5): {name: array or (array, dims)}}``: datasets for other types (e.g.
        the sinks' ``AccretionRadius`` in ``PartType5``), each with one row per particle of
        that type in their order in ``particles`` (or N rows), dims as for extra_gas_fields.

    Returns the path written (as a str).
    """
    path = os.fspath(path)
    if not isinstance(particles, Particles):
        raise ValueError(f"write_snapshot: particles must be a Particles, got {type(particles)!r}")
    time = _finite_float(time, "time")
    redshift = _finite_float(redshift, "redshift", minimum=-1.0, strict=True)
    box_size = _finite_float(box_size, "box_size", minimum=0.0)
    omega0 = _finite_float(omega0, "omega0", minimum=0.0)
    omega_lambda = _finite_float(omega_lambda, "omega_lambda")
    hubble_param = _finite_float(hubble_param, "hubble_param", minimum=0.0, strict=True)
    cgs, dimless, G = _resolve_units(units)
    n = particles.n
    if parameters is not None and not isinstance(parameters, Mapping):
        raise ValueError(f"write_snapshot: parameters must be a dict, got {type(parameters)!r}")
    flat_params = _flatten(parameters) if parameters else {}

    acc = _full_array("acceleration", acceleration, (n, 3))
    pot = _full_array("potential", potential, (n,))
    gas_mask = particles.ptype == 0
    n_gas = int(gas_mask.sum())
    gamma = _gamma_from(flat_params)
    gas_extra = _prepare_gas_extra(extra_gas_fields, n, n_gas, gas_mask, gamma)
    type_extra = {0: gas_extra}
    if extra_type_fields:
        if not isinstance(extra_type_fields, Mapping):
            raise ValueError(f"write_snapshot: extra_type_fields must be a dict, got "
                             f"{type(extra_type_fields)!r}")
        for t, fields in extra_type_fields.items():
            if t not in range(1, _NTYPES):
                raise ValueError(f"write_snapshot: extra_type_fields key {t!r} must be a "
                                 f"particle type 1..{_NTYPES - 1} (gas: extra_gas_fields)")
            mask = particles.ptype == t
            type_extra[t] = _prepare_gas_extra(fields, n, int(mask.sum()), mask, gamma,
                                               label=f"extra_type_fields[{t}]")
    for key in particles.extra:
        if key in _DIMS or key in _DESCRIPTIONS or key in gas_extra:
            raise ValueError(
                f"write_snapshot: Particles.extra[{key!r}] would overwrite a standard dataset"
            )
        if not isinstance(key, str) or not key or "/" in key:
            raise ValueError(f"write_snapshot: Particles.extra key {key!r} is not a valid name")
        arr = np.asarray(particles.extra[key])
        if arr.dtype.kind not in "biuf":
            raise ValueError(
                f"write_snapshot: Particles.extra[{key!r}] must be numeric, got {arr.dtype}"
            )
        if arr.ndim == 0 or arr.shape[0] != n:
            raise ValueError(
                f"write_snapshot: Particles.extra[{key!r}] must have length N = {n}, "
                f"got shape {arr.shape}"
            )

    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise FileNotFoundError(f"write_snapshot: directory {directory!r} does not exist")
    if os.path.isdir(path):
        raise IsADirectoryError(f"write_snapshot: {path!r} is a directory")

    with atomic_output(path) as tmp:
        f = h5py.File(tmp, "w")
        try:
            f.attrs[_UNFINISHED] = np.int32(1)  # removed as the last change: see the reader
            counts = np.bincount(particles.ptype.astype(np.int64), minlength=_NTYPES)[:_NTYPES]
            _write_header(f, counts, time=time, redshift=redshift, box_size=box_size,
                          omega0=omega0, omega_lambda=omega_lambda, hubble_param=hubble_param,
                          cgs=cgs, dimless=dimless)
            _write_units(f, cgs, dimless, G)
            _write_parameters(f, flat_params, dict(f["Header"].attrs), cgs)
            f.attrs["treesph_version"] = _version()
            for t in range(_NTYPES):
                if counts[t] == 0:
                    continue
                idx = np.flatnonzero(particles.ptype == t)
                idx = idx[np.argsort(particles.ids[idx], kind="stable")]
                _write_type_group(f, t, idx, particles, cgs, dimless, acc, pot,
                                  type_extra.get(t, {}))
            del f.attrs[_UNFINISHED]
            _write_manifest(f)
        finally:
            f.close()
    return path


def _version() -> str:
    try:
        from .. import __version__
    except ImportError:  # pragma: no cover
        return "unknown"
    return str(__version__)


def _gamma_from(flat: dict) -> float:
    for key in ("hydro.gamma", "gamma", "GAMMA"):
        if key in flat:
            try:
                return float(flat[key])
            except (TypeError, ValueError):
                pass
    return 5.0 / 3.0


def _full_array(name: str, value, shape: tuple) -> np.ndarray | None:
    if value is None:
        return None
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != shape:
        raise ValueError(f"write_snapshot: {name} must have shape {shape}, got {arr.shape}")
    bad = ~np.isfinite(arr)
    if bad.any():
        i = int(np.argmax(bad.reshape(shape[0], -1).any(axis=1)))
        raise ValueError(f"write_snapshot: {name} is not finite at particle index {i}")
    return arr


def _prepare_gas_extra(fields, n, n_gas, gas_mask, gamma, label="extra_gas_fields") -> dict:
    """name -> (values for the gas particles in particle order, dims); ``label`` names the
    argument in errors (also used for the other types' fields, with their mask and count)."""
    if not fields:
        return {}
    if not isinstance(fields, Mapping):
        raise ValueError(f"write_snapshot: {label} must be a dict, got {type(fields)!r}")
    if n_gas == 0:
        raise ValueError(f"write_snapshot: {label} given but there are no particles of that type")
    out = {}
    for name, value in fields.items():
        if not isinstance(name, str) or not name or "/" in name:
            raise ValueError(f"write_snapshot: {label} key {name!r} is not a valid name")
        if name in _STANDARD or name in _GAS_STANDARD or name in ("Acceleration", "Potential"):
            raise ValueError(
                f"write_snapshot: {label}[{name!r}] would overwrite a standard dataset"
            )
        dims = None
        if isinstance(value, tuple) and len(value) == 2 and not np.isscalar(value[1]):
            value, dims = value
            if len(dims) != 3:
                raise ValueError(
                    f"write_snapshot: {label}[{name!r}] dimensions must be "
                    f"(length, mass, time) exponents, got {dims!r}"
                )
            dims = tuple(Fraction(x).limit_denominator(1000) for x in dims)
        elif name == "Entropy":
            dims = _entropy_dims(gamma)
        else:
            dims = _DIMS.get(name)
        arr = np.asarray(value)
        if arr.dtype.kind not in "biuf":
            raise ValueError(
                f"write_snapshot: {label}[{name!r}] must be numeric, got {arr.dtype}"
            )
        if arr.ndim == 0 or arr.shape[0] not in (n, n_gas):
            raise ValueError(
                f"write_snapshot: {label}[{name!r}] must have length N = {n} or "
                f"N_type = {n_gas}, got shape {arr.shape}"
            )
        if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
            i = int(np.argmax(~np.isfinite(arr).reshape(arr.shape[0], -1).all(axis=1)))
            raise ValueError(f"write_snapshot: {label}[{name!r}] is not finite at row {i}")
        if arr.shape[0] == n and n != n_gas:
            arr = arr[gas_mask]
        if arr.dtype == np.bool_:
            arr = arr.astype(np.int8)
        out[name] = (arr, dims)
    return out


def _write_header(f, counts, *, time, redshift, box_size, omega0, omega_lambda, hubble_param,
                  cgs, dimless):
    h = f.create_group("Header")
    counts = np.asarray(counts, dtype=np.uint64)
    low = (counts & np.uint64(0xFFFFFFFF)).astype(np.uint32)
    high = (counts >> np.uint64(32)).astype(np.uint32)
    a = h.attrs
    a.create("NumPart_ThisFile", low, dtype=np.uint32)
    a.create("NumPart_Total", low, dtype=np.uint32)
    a.create("NumPart_Total_HighWord", high, dtype=np.uint32)
    # Masses are always written per particle, so the MassTable is all zeros (see docs).
    a.create("MassTable", np.zeros(_NTYPES), dtype=np.float64)
    a["Time"] = np.float64(time)
    a["Redshift"] = np.float64(redshift)
    a["BoxSize"] = np.float64(box_size)
    a["NumFilesPerSnapshot"] = np.int32(1)
    a["Omega0"] = np.float64(omega0)
    a["OmegaLambda"] = np.float64(omega_lambda)
    a["HubbleParam"] = np.float64(hubble_param)
    for flag in ("Flag_Sfr", "Flag_Cooling", "Flag_StellarAge", "Flag_Metals", "Flag_Feedback"):
        a[flag] = np.int32(0)
    a["Flag_DoublePrecision"] = np.int32(1)
    a["Flag_IC_Info"] = np.int32(0)
    a.create("Flag_Entropy_ICs", np.zeros(_NTYPES, dtype=np.uint32), dtype=np.uint32)
    for key in _UNIT_KEYS[:3]:
        a[key] = np.float64(cgs[key])
    # pynbody takes its time from Time_GYR (else it computes a cosmic age, meaningless for an
    # isolated run). Dimensionless runs write Time x 1 s, consistent with the unit numbers 1.0
    # that every reader sees there.
    a["Time_GYR"] = np.float64(_time_gyr(time, cgs, redshift, omega0, omega_lambda,
                                         hubble_param))


def _time_gyr(time, cgs, redshift, omega0, omega_lambda, hubble_param) -> float:
    """Header/Time in Gyr; for a comoving run (OmegaLambda or Omega0 non-zero, Time = a) the
    cosmic age at that redshift (astropy's LambdaCDM), as EAGLE's Time_GYR."""
    if omega0 != 0.0 or omega_lambda != 0.0:
        from astropy.cosmology import LambdaCDM

        cosmo = LambdaCDM(H0=100.0 * hubble_param, Om0=omega0, Ode0=omega_lambda)
        return float(cosmo.age(redshift).to_value(u.Gyr))
    return time * cgs["UnitTime_in_s"] / _GYR_IN_S


def _write_units(f, cgs, dimless, G):
    g = f.create_group("Units")
    one = lambda x: np.array([float(x)], dtype=np.float64)  # noqa: E731 (SWIFT style)
    g.attrs["Unit length in cgs (U_L)"] = one(cgs["UnitLength_in_cm"])
    g.attrs["Unit mass in cgs (U_M)"] = one(cgs["UnitMass_in_g"])
    g.attrs["Unit time in cgs (U_t)"] = one(cgs["UnitTime_in_s"])
    g.attrs["Unit current in cgs (U_I)"] = one(1.0)
    g.attrs["Unit temperature in cgs (U_T)"] = one(1.0)
    # GADGET names too: pynbody reads its units from here (Units/UnitVelocity_in_cm_per_s ...)
    for key in _UNIT_KEYS:
        g.attrs[key] = np.float64(cgs[key])
    g.attrs["UnitEnergy_in_cgs"] = np.float64(
        cgs["UnitMass_in_g"] * cgs["UnitVelocity_in_cm_per_s"] ** 2)
    g.attrs["UnitsAreDimensionless"] = np.int32(1 if dimless else 0)
    if G is not None:
        g.attrs["GravityConstantInternal"] = np.float64(G)


def _write_parameters(f, flat: dict, header: dict, cgs):
    g = f.create_group("Parameters")
    for key, value in flat.items():
        g.attrs[str(key)] = _attr_value(value)
    # GADGET-4 keeps these in Parameters, and pynbody reads Omega0, OmegaLambda, HubbleParam,
    # BoxSize, Time_GYR and the units from here once a Parameters group exists; yt merges
    # Parameters over Header. So they are repeated here with the Header's values.
    for key in ("BoxSize", "Omega0", "OmegaLambda", "HubbleParam", "Time_GYR"):
        if key in header:
            g.attrs[key] = header[key]
    for key in _UNIT_KEYS[:3]:
        g.attrs[key] = np.float64(cgs[key])
    for key in list(g.attrs):
        if key in header:  # a flat GADGET-2 parameter sharing a Header name: Header wins
            g.attrs[key] = header[key]


def _write_dataset(grp, name, data, dims, cgs, dimless, *, is_id=False, extra_tag=False):
    # Fletcher-32 checksums (a standard HDF5 filter every reader has) make a corrupted
    # dataset an error on reading instead of silently different numbers.
    data = np.asarray(data)
    ds = grp.create_dataset(name, data=data, fletcher32=data.size > 0)
    for k, v in _unit_attrs(name, dims, cgs, dimless, is_id=is_id).items():
        ds.attrs[k] = v
    if extra_tag:
        ds.attrs[_EXTRA_TAG] = np.int32(1)
    return ds


# --------------------------------------------------------------------------------------------
# integrity manifest
# --------------------------------------------------------------------------------------------
# HDF5 (in its default, most compatible format) checksums neither its object headers nor its
# attribute and link heaps, and Fletcher-32 covers raw chunk bytes only: a damaged datatype
# message, dataset name or attribute would change what is read without an error. So treesph
# writes a manifest -- dtype, shape and CRC-32 of every dataset, CRC-32 of every object's
# attributes -- and read_snapshot checks a file that has one against it.

_MANIFEST = "treesph_manifest"
_UNFINISHED = "treesph_unfinished_write"  # present while a file is being written
_EDITED = (" (if it was edited on purpose, read it with verify=False or delete its "
           "treesph_manifest attribute)")


def _crc(data) -> int:
    a = np.ascontiguousarray(data)
    return zlib.crc32(a.view(np.uint8).reshape(-1)) if a.size else 0


def _canonical(value) -> bytes:
    if isinstance(value, str):
        return b"s" + value.encode("utf-8", "surrogateescape")
    if isinstance(value, bytes):
        return b"b" + value
    a = np.asarray(value)
    if a.dtype.kind == "O":
        return b"o" + repr(a.tolist()).encode("utf-8", "surrogateescape")
    return a.dtype.str.encode() + repr(a.shape).encode() + a.tobytes()


def _attrs_crc(obj, skip=()) -> int:
    crc = 0
    for key in sorted(obj.attrs.keys()):
        if key in skip:
            continue
        crc = zlib.crc32(key.encode("utf-8", "surrogateescape") + b"\0"
                         + _canonical(obj.attrs[key]) + b"\0", crc)
    return crc


def _digest(obj, data=None) -> list:
    """[attrs crc] for a group, [attrs crc, dtype, shape, data crc] for a dataset."""
    if isinstance(obj, h5py.Dataset):
        arr = obj[()] if data is None else data
        return [_attrs_crc(obj), obj.dtype.str, list(obj.shape), _crc(arr)]
    return [_attrs_crc(obj, skip=(_MANIFEST,) if obj.name == "/" else ())]


def _objects(f) -> dict:
    out = {"/": f}
    f.visititems(lambda name, obj: out.__setitem__("/" + name, obj))
    return out


def _write_manifest(f) -> None:
    manifest = {name: _digest(obj) for name, obj in _objects(f).items()}
    f.attrs[_MANIFEST] = json.dumps(manifest, separators=(",", ":"), sort_keys=True)


def _verify_manifest(f, path: str, read: dict) -> None:
    """Check the file against its manifest; ``read``: dataset name -> array already read."""
    raw = _scalar(f.attrs[_MANIFEST])
    try:
        manifest = json.loads(raw)
        if not isinstance(manifest, dict):
            raise ValueError("not a JSON object")
    except (TypeError, ValueError) as exc:
        raise SnapshotError(f"read_snapshot: {path!r}: the integrity manifest of this treesph "
                            f"snapshot is damaged ({exc}){_EDITED}") from None
    objects = _objects(f)
    for name in sorted(set(manifest) | set(objects)):
        if name not in objects:
            raise SnapshotError(f"read_snapshot: {path!r}: {name.lstrip('/') or '/'}: missing "
                                f"(the file's manifest lists it): the file is damaged{_EDITED}")
        if name not in manifest:
            raise SnapshotError(f"read_snapshot: {path!r}: {name.lstrip('/')}: not in the "
                                f"file's manifest: the file is damaged{_EDITED}")
        if _digest(objects[name], read.get(name)) != manifest[name]:
            raise SnapshotError(f"read_snapshot: {path!r}: {name.lstrip('/') or '/'}: differs "
                                "from the file's manifest (dtype, shape, data or attributes): "
                                f"the file is damaged{_EDITED}")


def _write_type_group(f, t, idx, p: Particles, cgs, dimless, acc, pot, type_extra):
    """One PartType<t> group from the particles at indices idx (already sorted by id);
    ``type_extra``: this type's extra datasets (rows in the type's particle order)."""
    grp = f.create_group(f"PartType{t}")
    _write_dataset(grp, "Coordinates", p.pos[idx], _DIMS["Coordinates"], cgs, dimless)
    _write_dataset(grp, "Velocities", p.vel[idx], _DIMS["Velocities"], cgs, dimless)
    _write_dataset(grp, "ParticleIDs", p.ids[idx].astype(np.uint64), _DIMS["ParticleIDs"],
                   cgs, dimless, is_id=True)
    _write_dataset(grp, "Masses", p.mass[idx], _DIMS["Masses"], cgs, dimless)
    if t == 0:
        _write_dataset(grp, "InternalEnergy", p.u[idx], _DIMS["InternalEnergy"], cgs, dimless)
        _write_dataset(grp, "Density", p.rho[idx], _DIMS["Density"], cgs, dimless)
        _write_dataset(grp, "SmoothingLength", p.h[idx], _DIMS["SmoothingLength"], cgs, dimless)
    if type_extra:
        # the rows follow this type's particles' order in `particles`; idx is a permutation
        # of exactly those particles, so map through their rank.
        type_pos = np.flatnonzero(p.ptype == t)
        rank = np.empty(p.n, dtype=np.int64)
        rank[type_pos] = np.arange(type_pos.size)
        for name, (arr, dims) in type_extra.items():
            _write_dataset(grp, name, arr[rank[idx]], dims, cgs, dimless)
    if np.any(p.softening[idx] > 0):
        _write_dataset(grp, "Softenings", p.softening[idx], _DIMS["Softenings"], cgs, dimless)
    if acc is not None:
        _write_dataset(grp, "Acceleration", acc[idx], _DIMS["Acceleration"], cgs, dimless)
    if pot is not None:
        _write_dataset(grp, "Potential", pot[idx], _DIMS["Potential"], cgs, dimless)
    for key, value in p.extra.items():
        arr = np.asarray(value)[idx]
        if arr.dtype == np.bool_:
            arr = arr.astype(np.int8)
        _write_dataset(grp, str(key), arr, None, cgs, dimless, extra_tag=True)


# --------------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------------

def _scalar(v):
    """HDF5 attribute -> Python scalar where it is one (SWIFT stores 1-element arrays)."""
    if isinstance(v, np.ndarray) and v.size == 1 and v.ndim <= 1:
        v = v.reshape(()).item() if v.ndim else v.item()
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, bytes):
        v = v.decode("utf-8", errors="replace")
    return v


def _attrs_dict(attrs) -> dict:
    return {str(k): _scalar(v) for k, v in attrs.items()}


def _read_dims(name: str, attrs, gamma: float):
    """Dimensions (l, m, t) of a dataset from its attributes, else from its name, else None."""
    try:
        if "U_L exponent" in attrs:
            return tuple(Fraction(float(_scalar(attrs[k]))).limit_denominator(1000)
                         for k in ("U_L exponent", "U_M exponent", "U_t exponent"))
        if "length_scaling" in attrs:
            ls, ms, vs = (Fraction(float(_scalar(attrs[k]))).limit_denominator(1000)
                          for k in ("length_scaling", "mass_scaling", "velocity_scaling"))
            return (ls + vs, ms, -vs)  # L^ls M^ms V^vs with V = L/t
    except (KeyError, TypeError, ValueError):
        pass
    if name == "Entropy":
        return _entropy_dims(gamma)
    return _DIMS.get(name)


def _read_scale_exponents(attrs) -> tuple[float, float]:
    aexp = hexp = 0.0
    for key in ("a-scale exponent", "aexp-scale-exponent", "a_scaling"):
        if key in attrs:
            aexp = float(_scalar(attrs[key]))
            break
    for key in ("h-scale exponent", "h-scale-exponent", "h_scaling"):
        if key in attrs:
            hexp = float(_scalar(attrs[key]))
            break
    return aexp, hexp


class ParticleType(Mapping):
    """The datasets of one particle type: ``pt[name]`` is an astropy Quantity in physical
    units (dimensionless for dimensionless runs; ParticleIDs as a uint64 ndarray).

    ``pt.raw(name)`` gives the array as stored (code units), ``pt.unit(name)`` its unit.
    """

    def __init__(self, snapshot: "Snapshot", ptype: int, data: dict, meta: dict):
        self._snap = snapshot
        self.ptype = ptype
        self.name = PARTICLE_TYPES[ptype]
        self._data = data
        self._meta = meta  # name -> (dims or None, aexp, hexp, is_extra)

    @property
    def n(self) -> int:
        return int(self._data["ParticleIDs"].shape[0])

    def __len__(self) -> int:
        return len(self._data)

    def __iter__(self):
        return iter(self._data)

    @property
    def fields(self) -> tuple[str, ...]:
        return tuple(self._data)

    def raw(self, name: str) -> np.ndarray:
        try:
            return self._data[name]
        except KeyError:
            raise KeyError(
                f"PartType{self.ptype} has no dataset {name!r}; it has {sorted(self._data)}"
            ) from None

    def unit(self, name: str) -> u.UnitBase:
        self.raw(name)
        dims = self._meta[name][0]
        return self._snap._unit_for(dims)

    def __getitem__(self, name: str):
        arr = self.raw(name)
        if name == "ParticleIDs":
            return arr
        dims, aexp, hexp, _ = self._meta[name]
        unit = self._snap._unit_for(dims)
        factor = 1.0
        if aexp:
            factor *= self._snap.scale_factor ** aexp
        if hexp:
            factor *= self._snap.hubble_param ** hexp
        if factor != 1.0:
            return u.Quantity(arr * factor, unit)
        if arr.dtype.kind != "f":
            return u.Quantity(arr, unit)
        try:
            return u.Quantity(arr, unit, copy=False)
        except ValueError:  # a copy is unavoidable
            return u.Quantity(arr, unit)

    def __repr__(self) -> str:
        return (f"<PartType{self.ptype} ({self.name}): {self.n} particles, "
                f"fields {list(self._data)}>")


class Snapshot:
    """A GADGET-style HDF5 snapshot held in memory (see :func:`read_snapshot`).

    Attributes
    ----------
    path : str
    header : dict            the Header attributes (Python scalars / numpy arrays)
    parameters : dict        the Parameters attributes
    units : dict             UnitLength_in_cm, UnitMass_in_g, UnitVelocity_in_cm_per_s,
                             UnitTime_in_s (cgs numbers; all 1.0 when dimensionless)
    dimensionless : bool     True for dimensionless runs and for files without unit metadata
    G : float or None        G in code units where the file records it
    time : float             Header/Time in code units (the scale factor for comoving runs)
    redshift, box_size, hubble_param, scale_factor : float
    types : tuple[int]       particle types present
    files : list[str]        every file read (several for a multi-file snapshot)

    ``snap[t]`` (t = 0..5 or a name: "gas", "halo", "disc", "bulge", "stars", "sinks") gives a
    :class:`ParticleType`; ``snap.gas`` etc. are shortcuts.
    """

    def __init__(self, path, header, parameters, units, dimensionless, G, groups, meta):
        self.path = path
        self.header = header
        self.parameters = parameters
        self.units = units
        self.dimensionless = dimensionless
        self.G = G
        self.time = float(header["Time"])
        self.redshift = float(header.get("Redshift", 0.0))
        self.box_size = float(np.max(header.get("BoxSize", 0.0)))
        self.hubble_param = float(header.get("HubbleParam", 1.0))
        self.scale_factor = 1.0 / (1.0 + self.redshift)
        self.files = [path]  #: every file read (several for a multi-file snapshot)
        self._types = {t: ParticleType(self, t, groups[t], meta[t]) for t in sorted(groups)}

    @property
    def types(self) -> tuple[int, ...]:
        return tuple(self._types)

    @property
    def counts(self) -> dict[int, int]:
        return {t: pt.n for t, pt in self._types.items()}

    @property
    def n(self) -> int:
        return sum(self.counts.values())

    @property
    def time_quantity(self) -> u.Quantity:
        """Header/Time with the time unit (dimensionless for dimensionless runs)."""
        return self.time * self._unit_for(_d(0, 0, 1))

    @property
    def unit_system(self):
        """A :class:`treesph.units.UnitSystem` for the file's units."""
        from ..units import UnitSystem

        hdr = dict(self.units)
        hdr["UnitsAreDimensionless"] = int(self.dimensionless)
        if self.G is not None:
            hdr["GravityConstantInternal"] = self.G
        return UnitSystem.from_gadget(hdr)

    def _unit_for(self, dims) -> u.UnitBase:
        if self.dimensionless or dims is None:
            return u.dimensionless_unscaled
        l, m, t = (Fraction(x) for x in dims)
        if l == 0 and m == 0 and t == 0:
            return u.dimensionless_unscaled
        scale = (self.units["UnitLength_in_cm"] ** float(l) * self.units["UnitMass_in_g"]
                 ** float(m) * self.units["UnitTime_in_s"] ** float(t))
        bases, powers = [], []
        for b, p in ((u.cm, l), (u.g, m), (u.s, t)):
            if p != 0:
                bases.append(b)
                powers.append(p)
        return u.CompositeUnit(scale, bases, powers)

    def _key(self, key) -> int:
        if isinstance(key, str):
            names = {v: k for k, v in PARTICLE_TYPES.items()}
            if key not in names:
                raise KeyError(f"unknown particle type {key!r}; expected one of {list(names)}")
            return names[key]
        return int(key)

    def __getitem__(self, key) -> ParticleType:
        t = self._key(key)
        if t not in self._types:
            raise KeyError(
                f"{self.path}: no particles of type {t} ({PARTICLE_TYPES.get(t, '?')}); "
                f"types present: {list(self._types)}"
            )
        return self._types[t]

    def __contains__(self, key) -> bool:
        try:
            return self._key(key) in self._types
        except (KeyError, ValueError, TypeError):
            return False

    def __iter__(self):
        return iter(self._types.values())

    def __getattr__(self, name):
        if name in PARTICLE_TYPES.values():
            return self[name]
        raise AttributeError(name)

    def __repr__(self) -> str:
        counts = ", ".join(f"{PARTICLE_TYPES[t]}={n}" for t, n in self.counts.items())
        return f"<Snapshot {self.path!r}: time={self.time!r}, {counts}>"

    def to_particles(self) -> tuple[Particles, float]:
        """(Particles in code units, Header/Time) for restarting from this snapshot.

        Types are concatenated in type order, each sorted by id as stored. Arrays are taken as
        stored (no a or h factors applied); Softenings and extra datasets written by treesph
        come back as ``softening`` and ``extra``.
        """
        parts = list(self._types.values())
        if not parts:
            raise SnapshotError(f"{self.path!r}: snapshot holds no particles")

        def cat(name, shape_tail=(), default=0.0):
            out = []
            for pt in parts:
                if name in pt._data:
                    out.append(np.asarray(pt._data[name], dtype=np.float64)
                               .reshape((pt.n,) + shape_tail))
                else:
                    out.append(np.full((pt.n,) + shape_tail, default))
            return np.concatenate(out)

        extra_names = [k for pt in parts for k, m in pt._meta.items() if m[3]]
        extra = {}
        for key in dict.fromkeys(extra_names):
            chunks = []
            for pt in parts:
                if key not in pt._data:
                    raise SnapshotError(
                        f"{self.path!r}: extra dataset {key!r} is missing from "
                        f"PartType{pt.ptype}")
                chunks.append(np.asarray(pt._data[key]))
            if len({c.shape[1:] for c in chunks}) > 1:
                raise SnapshotError(f"{self.path!r}: extra dataset {key!r} has different "
                                    "shapes in different particle types")
            extra[key] = np.concatenate(chunks)
        try:
            p = self._make_particles(cat, parts, extra)
        except SnapshotError:
            raise
        except ValueError as exc:  # e.g. a zero mass, which Particles refuses
            raise SnapshotError(f"{self.path!r}: cannot be used as particles: {exc}") from None
        return p, self.time

    @staticmethod
    def _make_particles(cat, parts, extra) -> Particles:
        return Particles(
            pos=cat("Coordinates", (3,)),
            vel=cat("Velocities", (3,)),
            mass=cat("Masses"),
            ids=np.concatenate([pt._data["ParticleIDs"].astype(np.uint64) for pt in parts]),
            ptype=np.concatenate([np.full(pt.n, pt.ptype, dtype=np.int8) for pt in parts]),
            softening=cat("Softenings"),
            u=cat("InternalEnergy"),
            rho=cat("Density"),
            h=cat("SmoothingLength"),
            extra=extra,
        )


def _refuse_tmp(path: str) -> None:
    from .atomic import is_tmp_name

    if is_tmp_name(path):
        raise SnapshotError(f"read_snapshot: {path!r} is the temporary file of an unfinished "
                            "write (treesph.io.atomic), not a snapshot; its writer was killed or "
                            "is still writing")


def read_snapshot(path, *, periodic: bool | None = None, verify: bool = True) -> Snapshot:
    """Read a snapshot: GADGET-style HDF5 (ours, GADGET-2/3/4, SWIFT, GIZMO, ...), single or
    multi-file, or GADGET binary format 1 or 2 (single or multi-file; see
    :mod:`treesph.io.gadget_binary`).

    ``path`` may be a file (``snapshot_005.hdf5``; any file ``snapshot_005.K.hdf5`` of a
    multi-file snapshot, which reads all ``NumFilesPerSnapshot`` files), the base name of a
    multi-file snapshot (``snapdir_005/snapshot_005``), or a folder holding one snapshot
    (``snapdir_005/``). Temporary files of unfinished writes (``*.tmp-<pid>``) are never read.

    ``periodic``: True checks that every particle lies in the periodic box [0, BoxSize]
    (BoxSize must then be > 0); None (default) checks that only where the file itself says
    the run is periodic (``Parameters/PeriodicBoundariesOn = 1``, SWIFT's
    ``InitialConditions:periodic``, GADGET-4's ``Config/PERIODIC``, or a true ``*.periodic``
    parameter); False never checks. A BoxSize alone does not mean periodic: GADGET writes one
    for isolated runs too.

    Every value is checked as it is read: counts agree with the arrays, floats are finite,
    masses, energies, densities, smoothing lengths and softenings are >= 0, IDs are unique.
    treesph's own snapshots are also checked against their integrity manifest (CRC-32 of
    every dataset and attribute set; see docs/snapshots.md) unless ``verify=False`` (for a
    file edited on purpose).
    Raises FileNotFoundError for a missing file (or a missing file of a multi-file set) and
    :class:`SnapshotError` (a ValueError) naming the file, the dataset and the problem for
    anything else, including HDF5 errors from a damaged file.
    """
    path = os.fspath(path)
    first = _locate(path)
    _refuse_tmp(first)
    if not h5py.is_hdf5(first):
        from .gadget_binary import gadget_binary_kind, read_gadget_snapshot  # imports us

        if gadget_binary_kind(first) is not None:
            return read_gadget_snapshot(first, periodic=bool(periodic))
        if os.path.getsize(first) == 0:
            raise SnapshotError(f"read_snapshot: {first!r}: the file is empty (0 bytes)")
        raise SnapshotError(f"read_snapshot: {first!r} is not an HDF5 file, nor a GADGET "
                            "binary file (format 1 or 2)")
    files = _hdf5_file_list(first)
    parts = [_read_hdf5_file(f, periodic, verify) for f in files]
    return _merge_hdf5(files, parts)


_MULTI_HDF5 = re.compile(r"^(?P<base>.+)\.(?P<k>\d+)\.hdf5$")
_MULTI_BINARY = re.compile(r"^(?P<base>.+)\.0$")
_MAX_FILES = 1_000_000  # a NumFilesPerSnapshot beyond this is a damaged header


def _locate(path: str) -> str:
    """The (first) file to open for ``path``: itself, a multi-file base's ``.0`` file, or the
    one snapshot in a folder. FileNotFoundError / SnapshotError otherwise."""
    if os.path.isdir(path):
        return _locate_in_dir(path)
    if os.path.exists(path):
        if not os.access(path, os.R_OK):
            raise PermissionError(f"read_snapshot: {path!r}: no permission to read the file")
        return path
    if path.endswith(".hdf5"):  # snapshot_005.hdf5 when GADGET wrote snapshot_005.K.hdf5
        tried = [path[: -len(".hdf5")] + ".0.hdf5"]
    else:  # a base name: snapdir_005/snapshot_005
        tried = [path + ".hdf5", path + ".0.hdf5", path + ".0"]
    for cand in tried:
        if os.path.isfile(cand):
            return cand
    raise FileNotFoundError(f"read_snapshot: no such file: {path!r} (nor "
                            f"{', '.join(repr(os.path.basename(c)) for c in tried)})")


def _locate_in_dir(folder: str) -> str:
    from .atomic import is_tmp_name

    try:
        names = sorted(n for n in os.listdir(folder)
                       if not is_tmp_name(n) and os.path.isfile(os.path.join(folder, n)))
    except OSError as exc:
        raise SnapshotError(f"read_snapshot: {folder!r} is a directory that cannot be "
                            f"listed ({exc})") from None
    for pick in (lambda n: _MULTI_HDF5.match(n) and _MULTI_HDF5.match(n).group("k") == "0",
                 lambda n: _MULTI_BINARY.match(n) is not None,
                 lambda n: n.endswith(".hdf5")):
        found = [n for n in names if pick(n)]
        if len(found) == 1:
            return os.path.join(folder, found[0])
        if len(found) > 1:
            raise SnapshotError(
                f"read_snapshot: {folder!r} is a directory holding several snapshots "
                f"({', '.join(found[:5])}{', ...' if len(found) > 5 else ''}); name one")
    raise SnapshotError(
        f"read_snapshot: {folder!r} is a directory, not a snapshot file, and holds no "
        "snapshot (no NAME.0.hdf5 of a multi-file snapshot, no NAME.0, no single .hdf5 file)")


def _hdf5_file_list(first: str) -> list[str]:
    """All files of the HDF5 snapshot ``first`` belongs to (NumFilesPerSnapshot)."""
    where = "file"
    try:
        with h5py.File(first, "r") as f:
            if "Header" not in f:
                raise SnapshotError(f"read_snapshot: {first!r} has no 'Header' group, so it is "
                                    "not a GADGET-style snapshot")
            where = "Header"
            attrs = f["Header"].attrs
            nfiles = _scalar(attrs["NumFilesPerSnapshot"]) if "NumFilesPerSnapshot" in attrs \
                else 1
    except SnapshotError:
        raise
    except _H5_ERRORS as exc:
        raise _h5_fail(first, where, exc) from exc
    nfiles = _as_int(first, "Header/NumFilesPerSnapshot", nfiles, minimum=0)
    if nfiles > _MAX_FILES:
        raise SnapshotError(f"read_snapshot: {first!r}: Header/NumFilesPerSnapshot = {nfiles} "
                            f"is not a plausible number of files (> {_MAX_FILES})")
    if nfiles <= 1:
        return [first]
    m = _MULTI_HDF5.match(os.path.basename(first))
    if m is None:
        raise SnapshotError(
            f"read_snapshot: {first!r}: Header/NumFilesPerSnapshot = {nfiles}, but the name "
            "does not end in '.K.hdf5' as the files of a multi-file snapshot do "
            "(snapshot_005.0.hdf5, .1.hdf5, ...)")
    if int(m.group("k")) >= nfiles:
        raise SnapshotError(f"read_snapshot: {first!r}: file number {m.group('k')} but "
                            f"Header/NumFilesPerSnapshot = {nfiles}")
    folder = os.path.dirname(first)
    files = [os.path.join(folder, f"{m.group('base')}.{k}.hdf5") for k in range(nfiles)]
    for f in files:
        if not os.path.isfile(f):
            raise FileNotFoundError(
                f"read_snapshot: {first!r}: NumFilesPerSnapshot = {nfiles}, but file {f!r} of "
                "the snapshot does not exist")
    return files


# What h5py raises for a damaged or unreadable file: turned into SnapshotError naming the file.
_H5_ERRORS = (OSError, RuntimeError, KeyError, TypeError, ValueError, IndexError,
              AttributeError, OverflowError, UnicodeDecodeError)


def _h5_fail(path, where: str, exc: BaseException) -> SnapshotError:
    text = " ".join(str(exc).split()) or type(exc).__name__
    hint = ""
    if "checksum" in text.lower() or "filter" in text.lower():
        hint = " (a checksum does not match: the file is damaged)"
    return SnapshotError(f"read_snapshot: {os.fspath(path)!r}: {where}: cannot be read as "
                         f"HDF5{hint}: {type(exc).__name__}: {text}")


def _as_int(path, what: str, value, *, minimum: int | None = None) -> int:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise SnapshotError(f"read_snapshot: {path!r}: {what} = {value!r} is not a number") \
            from None
    if not math.isfinite(x) or not x.is_integer():
        raise SnapshotError(f"read_snapshot: {path!r}: {what} = {value!r} is not an integer")
    if minimum is not None and x < minimum:
        raise SnapshotError(f"read_snapshot: {path!r}: {what} = {value!r} is below {minimum}")
    return int(x)


def _header_float(path, header: dict, key: str, default=None, *, minimum=None) -> float:
    if key not in header:
        if default is None:
            raise SnapshotError(f"read_snapshot: {path!r}: Header lacks the {key!r} attribute")
        return default
    v = np.asarray(header[key])
    if v.dtype.kind not in "biuf" or v.size == 0:
        raise SnapshotError(f"read_snapshot: {path!r}: Header/{key} = {header[key]!r} is not "
                            "a number")
    x = float(np.max(v))
    if not np.all(np.isfinite(v)):
        raise SnapshotError(f"read_snapshot: {path!r}: Header/{key} = {header[key]!r} is not "
                            "finite")
    if minimum is not None and np.min(v) < minimum:
        raise SnapshotError(f"read_snapshot: {path!r}: Header/{key} = {header[key]!r} is "
                            f"below {minimum}")
    return x


def _header_vector(path, header: dict, key: str, *, required: bool, integer: bool):
    """A per-type 6-vector of the Header (counts or the MassTable), checked."""
    if key not in header:
        if required:
            raise SnapshotError(f"read_snapshot: {path!r}: Header lacks the {key!r} attribute")
        return np.zeros(_NTYPES, dtype=np.int64 if integer else np.float64)
    v = np.atleast_1d(np.asarray(header[key]))
    if v.ndim != 1 or v.dtype.kind not in "biuf":
        raise SnapshotError(f"read_snapshot: {path!r}: Header/{key} = {header[key]!r} is not a "
                            "vector of numbers (one per particle type)")
    vf = v.astype(np.float64)
    if not np.all(np.isfinite(vf)) or np.any(vf < 0):
        raise SnapshotError(f"read_snapshot: {path!r}: Header/{key} = {v.tolist()} must be "
                            "finite and >= 0 for every particle type")
    if integer:
        if v.dtype.kind == "f" and not np.all(vf == np.floor(vf)):
            raise SnapshotError(f"read_snapshot: {path!r}: Header/{key} = {v.tolist()} are "
                                "not whole numbers")
        out = v.astype(np.int64) if v.dtype.kind != "f" else vf.astype(np.int64)
    else:
        out = vf
    if out.size < _NTYPES:
        out = np.concatenate([out, np.zeros(_NTYPES - out.size, dtype=out.dtype)])
    return out


def _truthy(v) -> bool:
    v = _scalar(v)
    if isinstance(v, str):
        return v.strip().lower() in ("1", "true", "yes", "on")
    try:
        return bool(float(v))
    except (TypeError, ValueError):
        return False


def _says_periodic(f, parameters: dict) -> bool:
    """Whether the file records a periodic run (see read_snapshot)."""
    for key in ("PeriodicBoundariesOn", "InitialConditions:periodic"):
        if key in parameters:
            return _truthy(parameters[key])
    for key, value in parameters.items():
        if key.lower().endswith(".periodic") and _truthy(value):
            return True
    return "Config" in f and "PERIODIC" in f["Config"].attrs


def _box_vector(box) -> np.ndarray:
    b = np.atleast_1d(np.asarray(box, dtype=np.float64))
    return np.broadcast_to(b[:3] if b.size >= 3 else b[:1], (3,))


def _box_text(box) -> str:
    b = _box_vector(box)
    return f"[0, {float(b[0])!r}]" if np.all(b == b[0]) else \
        "[0, {!r}] x [0, {!r}] x [0, {!r}]".format(*b.tolist())


def outside_box(pos: np.ndarray, box) -> int | None:
    """Index of the first particle outside the periodic box [0, box] per axis, or None.

    The box is closed: x = BoxSize is the same point as x = 0, and float32 output of a
    coordinate just below BoxSize can round to it."""
    b = _box_vector(box)
    bad = np.any((pos < 0) | (pos > b), axis=1)
    return int(np.argmax(bad)) if bad.any() else None


# Datasets whose values must not be negative (masses may be 0: massless tracers).
_NON_NEGATIVE_DS = {"Masses", "InternalEnergy", "Entropy", "Density", "SmoothingLength",
                    "Softenings", "Pressure"}
_ONE_D = {"ParticleIDs", "Masses", "InternalEnergy", "Entropy", "Density", "SmoothingLength",
          "Softenings", "Pressure", "Potential"}
_THREE_D = {"Coordinates", "Velocities", "Acceleration"}


def _check_dataset(path, where: str, name: str, arr: np.ndarray, n: int, t: int):
    """Shape, type and values of one dataset of n particles of type t; returns it (IDs as
    uint64)."""
    rows = arr.shape[0] if arr.ndim else 0
    if rows != n:
        raise SnapshotError(f"read_snapshot: {path!r}: {where} has {rows} rows but the Header "
                            f"says {n} particles of type {t}")
    if name in _THREE_D and arr.shape != (n, 3):
        raise SnapshotError(f"read_snapshot: {path!r}: {where} has shape {arr.shape}, "
                            f"expected ({n}, 3)")
    if name in _ONE_D and arr.ndim != 1:
        raise SnapshotError(f"read_snapshot: {path!r}: {where} has shape {arr.shape}, "
                            f"expected ({n},)")
    if name == "ParticleIDs":
        if arr.dtype.kind not in "iu":
            raise SnapshotError(f"read_snapshot: {path!r}: {where} holds {arr.dtype}, not "
                                "integers")
        if arr.dtype.kind == "i" and n and arr.min() < 0:
            i = int(np.argmax(arr < 0))
            raise SnapshotError(f"read_snapshot: {path!r}: {where}: negative ID {arr[i]} for "
                                f"particle {i} of type {t}")
        return arr.astype(np.uint64, copy=False)
    if arr.dtype.kind == "f" and n:
        finite = np.isfinite(arr)
        if not finite.all():
            i = int(np.argmax(~finite.reshape(n, -1).all(axis=1)))
            raise SnapshotError(f"read_snapshot: {path!r}: {where}: non-finite value "
                                f"{arr[i].tolist()!r} for particle {i} of type {t}")
    if name in _NON_NEGATIVE_DS and arr.dtype.kind in "if" and n and arr.min() < 0:
        i = int(np.argmax(arr < 0))
        what = "mass" if name == "Masses" else "value"
        raise SnapshotError(f"read_snapshot: {path!r}: {where}: negative {what} {arr[i].item()!r} "
                            f"for particle {i} of type {t} (must be >= 0)")
    return arr


class _FilePart:
    __slots__ = ("header", "parameters", "units", "dimless", "G", "counts", "mass_table",
                 "groups", "meta", "periodic")


def _read_hdf5_file(path: str, periodic: bool | None, verify: bool = True) -> _FilePart:
    try:
        f = h5py.File(path, "r")
    except _H5_ERRORS as exc:
        raise _h5_fail(path, "file", exc) from exc
    with f:
        return _read_open_file(f, path, periodic, verify)


def _read_open_file(f, path: str, periodic: bool | None, verify: bool = True) -> _FilePart:
    where = "file"
    try:
        if _UNFINISHED in f.attrs:
            raise SnapshotError(f"read_snapshot: {path!r}: an unfinished write (its writer was "
                                "killed or is still writing): not a complete snapshot")
        where = "Header"
        if "Header" not in f:
            raise SnapshotError(f"read_snapshot: {path!r} has no 'Header' group, so it is not a "
                                "GADGET-style snapshot")
        header = _attrs_dict(f["Header"].attrs)
        counts = _header_vector(path, header, "NumPart_ThisFile", required=True, integer=True)
        _header_float(path, header, "Time")
        for key in ("Redshift", "Omega0", "OmegaLambda", "HubbleParam"):
            _header_float(path, header, key, 0.0)
        box = _header_float(path, header, "BoxSize", 0.0, minimum=0.0)
        mass_table = _header_vector(path, header, "MassTable", required=False, integer=False)
        if counts.size > _NTYPES and counts[_NTYPES:].any():
            _log.warning("%s: particles of types %s are not read (treesph knows GADGET's "
                         "types 0-5)", path,
                         [int(t) for t in np.flatnonzero(counts[_NTYPES:]) + _NTYPES])
        where = "Parameters"
        parameters = _attrs_dict(f["Parameters"].attrs) if "Parameters" in f else {}
        where = "Units"
        units, dimless, G = _read_units(f, header, parameters)
        gamma = _gamma_from(parameters)
        check_box = periodic if periodic is not None else _says_periodic(f, parameters)
        if check_box and not box > 0:
            raise SnapshotError(f"read_snapshot: {path!r}: Header/BoxSize = {box!r}, but the "
                                "run is periodic (a periodic box needs BoxSize > 0)")
        groups, meta, as_read = {}, {}, {}
        for t in range(_NTYPES):
            n = int(counts[t])
            name = f"PartType{t}"
            where = name
            if n == 0:
                if name in f and isinstance(f[name], h5py.Group):
                    for ds_name in ("ParticleIDs", "Coordinates"):
                        ds = f[name].get(ds_name)
                        if isinstance(ds, h5py.Dataset) and ds.shape and ds.shape[0] > 0:
                            raise SnapshotError(
                                f"read_snapshot: {path!r}: {name}/{ds_name} has "
                                f"{ds.shape[0]} rows but Header/NumPart_ThisFile[{t}] is 0")
                continue
            if name not in f or not isinstance(f[name], h5py.Group):
                raise SnapshotError(
                    f"read_snapshot: {path!r}: Header says {n} particles of type {t} but there "
                    f"is no {name!r} group")
            g = f[name]
            for ds_name in ("Coordinates", "Velocities", "ParticleIDs"):
                if not isinstance(g.get(ds_name), h5py.Dataset):
                    raise SnapshotError(f"read_snapshot: {path!r}: {name} lacks the "
                                        f"{ds_name!r} dataset")
            if not isinstance(g.get("Masses"), h5py.Dataset) and not mass_table[t] > 0:
                raise SnapshotError(f"read_snapshot: {path!r}: {name} has no 'Masses' dataset "
                                    f"and MassTable[{t}] is 0")
            data, m = {}, {}
            for ds_name in list(g.keys()):
                ds = g.get(ds_name)
                if not isinstance(ds, h5py.Dataset):
                    continue  # nested groups (e.g. ElementAbundance) are not read
                where = f"{name}/{ds_name}"
                if ds.dtype.kind not in "biuf":
                    continue  # strings or compound data: not particle arrays
                if ds.ndim == 0 or ds.shape[0] != n:  # before reading what may be huge
                    _check_dataset(path, where, ds_name, np.empty(ds.shape[:1] + (0,)), n, t)
                raw = ds[()]
                as_read["/" + where] = raw
                arr = _check_dataset(path, where, ds_name, raw, n, t)
                data[ds_name] = arr
                aexp, hexp = _read_scale_exponents(ds.attrs)
                m[ds_name] = (_read_dims(ds_name, ds.attrs, gamma), aexp, hexp,
                              bool(_scalar(ds.attrs.get(_EXTRA_TAG, 0))))
            if "Masses" not in data:
                data["Masses"] = np.full(n, mass_table[t])
                m["Masses"] = (_DIMS["Masses"], 0.0, 0.0, False)
            if check_box:
                i = outside_box(np.asarray(data["Coordinates"], dtype=np.float64), box)
                if i is not None:
                    raise SnapshotError(
                        f"read_snapshot: {path!r}: {name}/Coordinates: particle {i} of type "
                        f"{t} (ID {int(data['ParticleIDs'][i])}) at "
                        f"{data['Coordinates'][i].tolist()} lies outside the periodic box "
                        f"{_box_text(header['BoxSize'])}")
            groups[t], meta[t] = data, m
        if verify and _MANIFEST in f.attrs:
            where = "manifest"
            _verify_manifest(f, path, as_read)
    except SnapshotError:
        raise
    except _H5_ERRORS as exc:
        raise _h5_fail(path, where, exc) from exc
    part = _FilePart()
    part.header, part.parameters = header, parameters
    part.units, part.dimless, part.G = units, dimless, G
    part.counts, part.mass_table = counts[:_NTYPES], mass_table[:_NTYPES]
    part.groups, part.meta, part.periodic = groups, meta, bool(check_box)
    return part


def _merge_hdf5(files: list[str], parts: list[_FilePart]) -> Snapshot:
    """One Snapshot from the files of a (multi-file) snapshot, checked against each other."""
    first, p0 = files[0], parts[0]
    counts = np.zeros(_NTYPES, dtype=np.int64)
    for f, p in zip(files, parts):
        counts += p.counts
        if f is first:
            continue
        if not np.array_equal(p.mass_table, p0.mass_table):
            raise SnapshotError(f"read_snapshot: {f!r}: Header/MassTable {p.mass_table.tolist()}"
                                f" differs from the first file's {p0.mass_table.tolist()}")
        for key in ("Time", "NumFilesPerSnapshot"):
            if _scalar(p.header.get(key)) != _scalar(p0.header.get(key)):
                raise SnapshotError(f"read_snapshot: {f!r}: Header/{key} = "
                                    f"{p.header.get(key)!r} differs from the first file's "
                                    f"{p0.header.get(key)!r}")
    if "NumPart_Total" in p0.header:
        total = _header_vector(first, p0.header, "NumPart_Total", required=True, integer=True)
        high = _header_vector(first, p0.header, "NumPart_Total_HighWord", required=False,
                              integer=True)
        total = total[:_NTYPES] + (high[:_NTYPES] << 32)
        if total.any() and not np.array_equal(total, counts):
            raise SnapshotError(
                f"read_snapshot: {first!r}: Header/NumPart_Total (with NumPart_Total_HighWord) "
                f"= {total.tolist()} but the {len(files)} file(s) hold {counts.tolist()} "
                "particles (NumPart_ThisFile summed)")
    groups, meta = {}, {}
    for t in range(_NTYPES):
        holding = [(f, p) for f, p in zip(files, parts) if t in p.groups]
        if not holding:
            continue
        names = list(holding[0][1].groups[t])
        for f, p in holding[1:]:
            if set(p.groups[t]) != set(names):
                raise SnapshotError(
                    f"read_snapshot: {f!r}: PartType{t} holds datasets "
                    f"{sorted(p.groups[t])} but {holding[0][0]!r} holds {sorted(names)}")
        if len(holding) == 1:
            groups[t] = holding[0][1].groups[t]
        else:
            groups[t] = {k: np.concatenate([p.groups[t][k] for _, p in holding]) for k in names}
        meta[t] = holding[0][1].meta[t]
    _check_unique(files, groups)
    header = dict(p0.header)
    if len(files) > 1:
        header["NumPart_ThisFile"] = counts
    snap = Snapshot(first, header, p0.parameters, p0.units, p0.dimless, p0.G, groups, meta)
    snap.files = list(files)
    return snap


def _check_unique(files: list[str], groups: dict) -> None:
    if not groups:
        return
    ids = np.concatenate([groups[t]["ParticleIDs"] for t in sorted(groups)])
    if ids.size < 2:
        return
    s = np.sort(ids, kind="stable")  # near O(N) on our id-sorted types
    dup = s[1:] == s[:-1]
    if dup.any():
        where = files[0] if len(files) == 1 else f"{files[0]} (+{len(files) - 1} more files)"
        raise SnapshotError(
            f"read_snapshot: {where!r}: ParticleIDs: duplicate particle IDs "
            f"({int(dup.sum())} repeated; e.g. ID {int(s[1:][dup][0])})")


def read_snapshot_units(path) -> dict[str, float]:
    """The unit numbers of a snapshot (cgs; all 1.0 if dimensionless) without reading data."""
    first = _locate(os.fspath(path))
    if not h5py.is_hdf5(first):
        raise SnapshotError(f"read_snapshot_units: {first!r} is not an HDF5 file")
    try:
        with h5py.File(first, "r") as f:
            if "Header" not in f:
                raise SnapshotError(f"read_snapshot_units: {first!r} has no 'Header' group")
            header = _attrs_dict(f["Header"].attrs)
            parameters = _attrs_dict(f["Parameters"].attrs) if "Parameters" in f else {}
            units, _, _ = _read_units(f, header, parameters)
    except SnapshotError:
        raise
    except _H5_ERRORS as exc:
        raise _h5_fail(first, "Units", exc) from exc
    return units


def _read_units(f, header: dict, parameters: dict):
    """Unit numbers from Units (GADGET or SWIFT names), Header or Parameters (GADGET-4)."""
    sources = []
    if "Units" in f:
        sources.append(_attrs_dict(f["Units"].attrs))
    sources += [header, parameters]
    swift = {"UnitLength_in_cm": "Unit length in cgs (U_L)",
             "UnitMass_in_g": "Unit mass in cgs (U_M)",
             "UnitTime_in_s": "Unit time in cgs (U_t)"}
    found = {}
    for key in ("UnitLength_in_cm", "UnitMass_in_g", "UnitVelocity_in_cm_per_s",
                "UnitTime_in_s"):
        for src in sources:
            if key in src:
                found[key] = float(src[key])
                break
            if key in swift and swift[key] in src:
                found[key] = float(src[swift[key]])
                break
    if "UnitVelocity_in_cm_per_s" not in found and {"UnitLength_in_cm", "UnitTime_in_s"} <= \
            found.keys():
        found["UnitVelocity_in_cm_per_s"] = found["UnitLength_in_cm"] / found["UnitTime_in_s"]
    flag = 0
    G = None
    for src in sources:
        if "UnitsAreDimensionless" in src:
            flag = int(src["UnitsAreDimensionless"])
            break
    for src in sources:
        if "GravityConstantInternal" in src:
            G = float(src["GravityConstantInternal"]) or None
            break
    have = all(k in found for k in _UNIT_KEYS[:3])
    if not have or flag:
        return {k: 1.0 for k in _UNIT_KEYS}, True, G
    found["UnitTime_in_s"] = found["UnitLength_in_cm"] / found["UnitVelocity_in_cm_per_s"]
    return found, False, G


# --------------------------------------------------------------------------------------------
# summary
# --------------------------------------------------------------------------------------------

def snapshot_summary(path) -> str:
    """A human-readable summary of a snapshot (for ``treesph info``)."""
    snap = read_snapshot(path)
    info = getattr(snap, "format_info", None)
    kind = (f"GADGET binary snapshot (format {info['format']}, {info['byteorder']} endian)"
            if info is not None else "GADGET-style HDF5 snapshot")
    if len(snap.files) > 1:
        kind += f" in {len(snap.files)} files"
    lines = [f"{snap.path}: {kind}"]
    t_line = f"time {snap.time:.6g}"
    if not snap.dimensionless:
        t_line += f" code units = {snap.time * snap.units['UnitTime_in_s'] / _GYR_IN_S:.6g} Gyr"
    t_line += f"   redshift {snap.redshift:.6g}"
    t_line += (f"   box size {snap.box_size:.6g} (periodic)" if snap.box_size > 0
               else "   box size 0 (isolated)")
    lines.append(t_line)
    if snap.dimensionless:
        g = f", G = {snap.G:.6g}" if snap.G is not None else ""
        lines.append(f"units: dimensionless{g}")
    else:
        cu = snap.units
        lines.append(
            "units: length {:.6g} cm ({:.6g} kpc), mass {:.6g} g ({:.6g} Msun), velocity {:.6g} "
            "cm/s ({:.6g} km/s), time {:.6g} s ({:.6g} Gyr){}".format(
                cu["UnitLength_in_cm"], cu["UnitLength_in_cm"] / u.kpc.to(u.cm),
                cu["UnitMass_in_g"], cu["UnitMass_in_g"] / u.Msun.to(u.g),
                cu["UnitVelocity_in_cm_per_s"], cu["UnitVelocity_in_cm_per_s"] / 1e5,
                cu["UnitTime_in_s"], cu["UnitTime_in_s"] / _GYR_IN_S,
                f", G = {snap.G:.6g}" if snap.G is not None else "")
        )
    lines.append(f"{'type':<5} {'name':<6} {'count':>10} {'total mass':>14}  fields")
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    total_mass = 0.0
    for pt in snap:
        mass = float(np.sum(pt.raw("Masses"), dtype=np.float64))
        total_mass += mass
        pos = np.asarray(pt.raw("Coordinates"), dtype=np.float64)
        lo = np.minimum(lo, pos.min(axis=0))
        hi = np.maximum(hi, pos.max(axis=0))
        lines.append(f"{pt.ptype:<5} {pt.name:<6} {pt.n:>10d} {mass:>14.6g}  "
                     + " ".join(pt.fields))
    lines.append(f"{'all':<5} {'':<6} {snap.n:>10d} {total_mass:>14.6g}")
    if snap.n:
        box = " x ".join(f"[{a:.6g}, {b:.6g}]" for a, b in zip(lo, hi))
        lines.append(f"bounding box (code units): {box}")
    return "\n".join(lines)
