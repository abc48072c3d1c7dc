"""GADGET-2 parameter files (``run.param``) -> treesph configurations.

GADGET-2 reads its parameter file line by line (Springel 2005; GADGET-2 user guide, section 5;
begrun.c ``read_parameter_file``): the first two whitespace-separated words of a line are a tag
and its value, anything after them is ignored, lines whose first word starts with ``%`` are
comments, lines with fewer than two words are skipped, every tag may appear only once and an
unknown tag is an error. :func:`parse_gadget_params` follows those rules (a tag without a value
is an error here, as GADGET then stops for the missing tag) and checks each value's type.

Every key with a treesph meaning is mapped into a config dict of the schema in
:mod:`treesph.config` (``GadgetParams.to_treesph_dict()``, accepted by ``load_config``):

- InitCondFile -> ics.type = "file", ics.file (".hdf5" appended for ICFormat 3, as GADGET does;
  made absolute against ``base_dir`` where one is known, so the converted TOML works from any
  folder);
- OutputDir, SnapshotFileBase -> output.dir, output.snapshot_base;
- TimeBegin, TimeMax -> timestepping.t_begin, t_end; MaxSizeTimestep -> dt_max;
  MinSizeTimestep -> dt_min (0 = no limit: treesph's smallest bin); ErrTolIntAccuracy -> eta
  (GADGET-2's TypeOfTimestepCriterion 0, dt = sqrt(2 eta eps / |a|), is treesph's);
- TimeOfFirstSnapshot, TimeBetSnapshot (or OutputListOn + OutputListFilename) -> the output
  times GADGET-2 would write, including its final snapshot at TimeMax;
- ErrTolTheta, TypeOfOpeningCriterion (0 geometric, 1 relative), ErrTolForceAcc ->
  gravity.theta, criterion, alpha;
- Softening{Gas,Halo,Disk,Bulge,Stars,Bndry} -> ``softening_by_type`` (the Plummer-equivalent
  eps of each type; GADGET-2's spline reaches zero at 2.8 eps, like treesph's "spline" kernel)
  and gravity.softening = the largest of them among the types present in the IC file (see
  :attr:`GadgetParams.softening_by_type`);
- UnitLength_in_cm, UnitMass_in_g, UnitVelocity_in_cm_per_s, GravityConstantInternal -> [units];
- CourantFac, DesNumNgb, MaxNumNgbDeviation, ArtBulkViscConst, InitGasTemp, MinGasTemp,
  MinGasHsmlFractional -> :attr:`GadgetParams.hydro` (GADGET's meanings kept, see there).

- ComovingIntegrationOn 1 -> [cosmology] enabled with Omega0, OmegaLambda, OmegaBaryon,
  HubbleParam (TimeBegin/TimeMax are then scale factors, MaxSizeTimestep a step in ln a, and
  TimeBetSnapshot the factor between snapshot scale factors, as in GADGET-2);
  Softening*MaxPhys are ignored with a note (treesph's softening stays comoving);
- PeriodicBoundariesOn 1, BoxSize -> gravity.box (TreePM) and, with SPH, hydro.box.

Keys that only tune GADGET's memory, MPI, restart or file bookkeeping are recorded in
``.ignored`` (and logged); an unknown key is an error.
"""

from __future__ import annotations

import difflib
import json
import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .config import SCHEMA, ConfigError

__all__ = ["GadgetParams", "parse_gadget_params", "read_gadget_params", "GADGET2_KEYS"]

_log = logging.getLogger(__name__)

# Every tag GADGET-2.0.7's begrun.c accepts, with its type.
GADGET2_KEYS: dict[str, str] = {
    **{k: "str" for k in (
        "InitCondFile", "OutputDir", "SnapshotFileBase", "EnergyFile", "CpuFile", "InfoFile",
        "TimingsFile", "RestartFile", "ResubmitCommand", "OutputListFilename")},
    **{k: "int" for k in (
        "OutputListOn", "PeriodicBoundariesOn", "ComovingIntegrationOn", "ICFormat",
        "SnapFormat", "NumFilesPerSnapshot", "NumFilesWrittenInParallel", "ResubmitOn",
        "TypeOfTimestepCriterion", "TypeOfOpeningCriterion", "BufferSize")},
    **{k: "float" for k in (
        "Omega0", "OmegaBaryon", "OmegaLambda", "HubbleParam", "BoxSize", "TimeOfFirstSnapshot",
        "CpuTimeBetRestartFile", "TimeBetStatistics", "TimeBegin", "TimeMax", "TimeBetSnapshot",
        "UnitVelocity_in_cm_per_s", "UnitLength_in_cm", "UnitMass_in_g",
        "TreeDomainUpdateFrequency", "ErrTolIntAccuracy", "ErrTolTheta", "ErrTolForceAcc",
        "MinGasHsmlFractional", "MaxSizeTimestep", "MinSizeTimestep", "MaxRMSDisplacementFac",
        "ArtBulkViscConst", "CourantFac", "DesNumNgb", "MaxNumNgbDeviation", "TimeLimitCPU",
        "SofteningHalo", "SofteningDisk", "SofteningBulge", "SofteningGas", "SofteningStars",
        "SofteningBndry", "SofteningHaloMaxPhys", "SofteningDiskMaxPhys",
        "SofteningBulgeMaxPhys", "SofteningGasMaxPhys", "SofteningStarsMaxPhys",
        "SofteningBndryMaxPhys", "PartAllocFactor", "TreeAllocFactor",
        "GravityConstantInternal", "InitGasTemp", "MinGasTemp")},
}

_SOFTENING_KEYS = ("SofteningGas", "SofteningHalo", "SofteningDisk", "SofteningBulge",
                   "SofteningStars", "SofteningBndry")  # index = GADGET particle type

# Keys that never change what treesph computes, with the reason shown in .ignored.
_BOOKKEEPING = {
    "EnergyFile": "GADGET's energy log; treesph writes diagnostics.csv in output.dir",
    "InfoFile": "GADGET's step log",
    "TimingsFile": "GADGET's timing log",
    "CpuFile": "GADGET's CPU-time log",
    "RestartFile": "restart files (not supported yet)",
    "CpuTimeBetRestartFile": "restart files (not supported yet)",
    "TimeLimitCPU": "job control (wall-clock limit)",
    "ResubmitOn": "job control (resubmission)",
    "ResubmitCommand": "job control (resubmission)",
    "BufferSize": "MPI communication buffer size",
    "PartAllocFactor": "memory allocation",
    "TreeAllocFactor": "memory allocation",
    "TreeDomainUpdateFrequency": "domain decomposition / tree rebuild bookkeeping; treesph "
                                 "rebuilds its tree as the active set needs",
    "MaxRMSDisplacementFac": "used only with GADGET's PM mesh (PMGRID)",
    "SnapFormat": "snapshot file format; treesph writes GADGET-style HDF5 (SnapFormat 3)",
    "NumFilesPerSnapshot": "files per snapshot; treesph writes one file per output",
    "NumFilesWrittenInParallel": "parallel I/O bookkeeping",
    "TimeBetStatistics": "interval of GADGET's energy statistics; treesph writes a "
                         "diagnostics row every output.diagnostics_every steps",
}
# Keys that have a meaning only in comoving integration (refused below) or periodic boxes.
_COMOVING_ONLY = ("Omega0", "OmegaLambda", "OmegaBaryon", "HubbleParam",
                  *(k + "MaxPhys" for k in _SOFTENING_KEYS))

# treesph's output-time slack (config._COUNT_SLACK): a TimeMax that is a whole number of
# TimeBetSnapshot steps after the first snapshot gets its snapshot despite round-off.
_COUNT_SLACK = 1e-9
_MAX_OUTPUTS = 100_000  # the config's cap on the number of snapshots
_SAME_TIME_RTOL = 1e-12  # two output times closer than this (relative) are one output
_GADGET2_G_CGS = 6.672e-8  # GADGET-2's allvars.h GRAVITY, for the note on G only
# GADGET-2's hydrogen mass fraction (allvars.h HYDROGEN_MASSFRAC), for InitGasTemp -> u.
_HYDROGEN_MASSFRAC = 0.76


@dataclass
class GadgetParams:
    """A parsed GADGET-2 parameter file and its treesph meaning.

    Attributes
    ----------
    source : str or None        the file read (None for text)
    values : dict               every key as given, typed (str / int / float)
    ignored : list[(key, reason)]  keys that only tune GADGET's bookkeeping (also logged)
    notes : list[str]           choices made in the mapping that a user should know about
    softening_by_type : tuple   Plummer-equivalent softening eps of GADGET types 0..5 (0 where
                                not given); GADGET-2 (UNEQUALSOFTENINGS) softens a pair with
                                the larger of the two types' eps
    types_present : tuple or None  particle types found in the IC file's header (None if it
                                could not be read)
    cosmology : dict            Omega0, OmegaLambda, OmegaBaryon, HubbleParam, BoxSize as given
                                (header values for snapshots; unused in a Newtonian run)
    units_cgs : dict            UnitLength_in_cm, UnitMass_in_g, UnitVelocity_in_cm_per_s given
    hydro : dict                the SPH parameters in GADGET-2's meaning, for a [hydro] section:
        ``h_definition``: "support_radius" (GADGET's h: W(r, h) = 0 for r >= h);
        ``n_ngb``: DesNumNgb, the neighbour number N = 4/3 pi h^3 rho / m that fixes h;
        ``n_ngb_tolerance``: MaxNumNgbDeviation (|N - n_ngb| allowed);
        ``eta``: (3 n_ngb / (4 pi))^(1/3), the same as h = eta (m / rho)^(1/3);
        ``courant``: CourantFac in GADGET-2's form dt = 2 C h / v_sig,
        v_sig = max_j (c_i + c_j - 3 w_ij), w_ij = min(0, v_ij . r_ij / |r_ij|);
        ``alpha_visc``: ArtBulkViscConst, alpha of GADGET-2's signal-velocity viscosity
        (Monaghan 1997) with the Balsara switch;
        ``init_temperature_K``: InitGasTemp (sets u of gas read with u = 0, as GADGET-2 does;
        0 = off), ``init_u``: that temperature as u in code units (None without units or
        when 0); ``min_temperature_K``: MinGasTemp (floor; 0 = none), ``min_u`` likewise;
        ``min_h_over_softening``: MinGasHsmlFractional (h >= this x the gas softening).
    """

    source: str | None
    values: dict[str, Any]
    ignored: list[tuple[str, str]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    softening_by_type: tuple = (0.0,) * 6
    types_present: tuple | None = None
    cosmology: dict = field(default_factory=dict)
    units_cgs: dict = field(default_factory=dict)
    hydro: dict = field(default_factory=dict)
    _config: dict = field(default_factory=dict, repr=False)

    def to_treesph_dict(self) -> dict:
        """The run configuration as a dict of sections that ``treesph.config.load_config``
        accepts. The SPH parameters (``hydro``) that have a treesph meaning form the [hydro]
        section, with ``enabled = true`` when the IC file holds gas (as GADGET-2 does)."""
        out = json.loads(json.dumps(self._config))  # a deep copy of plain values
        if "hydro" in SCHEMA:
            known = SCHEMA["hydro"]
            sec = {k: v for k, v in self.hydro.items() if k in known and v is not None}
            if self.types_present and 0 in self.types_present:
                # GADGET-2 runs SPH whenever the ICs hold gas (type 0)
                sec = {"enabled": True, **sec}
            if sec:
                out["hydro"] = sec
        return out

    def softening_for(self, ptype) -> Any:
        """The Plummer-equivalent softening of GADGET type(s) ``ptype`` (int or int array)."""
        import numpy as np

        table = np.asarray(self.softening_by_type, dtype=np.float64)
        return table[np.asarray(ptype, dtype=np.int64)]

    def to_toml(self, *, ignored_as_comments: bool = True) -> str:
        """TOML text of :meth:`to_treesph_dict` (for ``treesph convert-params``), with the
        notes and the SPH parameters as comments, and the ignored keys too unless
        ``ignored_as_comments=False`` (the CLI logs them on stderr instead)."""
        src = self.source or "a GADGET-2 parameter file"
        lines = [f"# Converted from {src} by treesph.gadget_params."]
        for note in self.notes:
            lines += _comment(f"note: {note}")
        cfg = self.to_treesph_dict()
        for name in SCHEMA:
            sec = cfg.get(name)
            if not sec:
                continue
            lines.append("")
            lines.append(f"[{name}]")
            for key, value in sec.items():
                lines.append(f"{key} = {_toml_value(value)}")
        if self.hydro and "hydro" not in cfg:
            lines.append("")
            lines.append("# SPH parameters in GADGET-2's meaning (h = kernel support radius), "
                         "for a [hydro]")
            lines.append("# section once treesph has one:")
            for key, value in self.hydro.items():
                lines.append(f"# {key} = {_toml_value(value)}")
        if self.ignored and ignored_as_comments:
            lines.append("")
            lines.append("# GADGET-2 keys with no effect in treesph:")
            for key, why in self.ignored:
                lines.append(f"#   {key} = {self.values[key]!r}: {why}")
        return "\n".join(lines) + "\n"


def _comment(text: str, width: int = 96) -> list[str]:
    words, out, line = text.split(), [], "#"
    for w in words:
        if len(line) + 1 + len(w) > width and line != "#":
            out.append(line)
            line = "#  "
        line += " " + w
    out.append(line)
    return out


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        text = repr(v)
        return text if any(c in text for c in ".en") else text + ".0"
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string: JSON's escapes are TOML's
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if v is None:
        raise ValueError("to_toml: None has no TOML form")
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise ValueError(f"to_toml: cannot write {v!r} ({type(v).__name__})")


# --------------------------------------------------------------------------------------------
# parsing
# --------------------------------------------------------------------------------------------

def read_gadget_params(path, *, base_dir=None) -> GadgetParams:
    """Read and map a GADGET-2 parameter file (see :func:`parse_gadget_params`).

    ``base_dir``: the folder GADGET would run in, against which relative paths in the file
    (InitCondFile, OutputListFilename) are looked up; default: the parameter file's folder.
    """
    path = Path(os.fspath(path))
    if not path.is_file():
        raise FileNotFoundError(2, "GADGET parameter file not found", str(path))
    try:
        text = path.read_text()
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a text parameter file ({exc})", key=None, value=None,
                          expected="a GADGET-2 text parameter file") from None
    return parse_gadget_params(text, source=str(path),
                               base_dir=path.parent if base_dir is None else base_dir)


def parse_gadget_params(text: str, *, source: str | None = None, base_dir=None) -> GadgetParams:
    """Parse GADGET-2 parameter-file text and map it to treesph (module docstring).

    Raises ConfigError (a ValueError) naming the key, the line and the value for an unknown
    or repeated key, a key without a value, a value of the wrong type, and a setting treesph
    cannot honour (ComovingIntegrationOn 1, PeriodicBoundariesOn 1, ...).
    """
    where = source or "GADGET parameters"
    values: dict[str, Any] = {}
    lines: dict[str, int] = {}
    for lineno, raw in enumerate(text.splitlines(), start=1):
        words = raw.split()
        if not words or words[0].startswith("%"):
            continue
        key = words[0]
        at = f"{where}:{lineno}"
        if key.startswith("#"):
            raise ConfigError(f"{at}: {raw.strip()!r}: GADGET parameter files start comments "
                              "with '%', not '#'", key=key, value=raw, expected="'%' comment")
        if key not in GADGET2_KEYS:
            close = difflib.get_close_matches(key, GADGET2_KEYS, n=1, cutoff=0.6)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(f"{at}: unknown GADGET-2 parameter {key!r}{hint}", key=key,
                              value=words[1] if len(words) > 1 else None,
                              expected="a GADGET-2 parameter name")
        if key in values:
            raise ConfigError(f"{at}: {key} is given twice (first on line {lines[key]}); "
                              "GADGET-2 allows each parameter once", key=key, value=words[1:2],
                              expected="one definition")
        if len(words) < 2:
            raise ConfigError(f"{at}: {key} has no value", key=key, value=None,
                              expected=f"{key} <{GADGET2_KEYS[key]}>")
        values[key] = _typed(at, key, words[1])
        lines[key] = lineno
    return _map(values, lines, where, source, base_dir)


def _typed(at: str, key: str, word: str):
    kind = GADGET2_KEYS[key]
    if kind == "str":
        return word
    try:
        x = float(word)
    except ValueError:
        what = "an integer" if kind == "int" else "a number"
        raise ConfigError(f"{at}: {key} = {word!r}: expected {what}", key=key, value=word,
                          expected=what) from None
    if not math.isfinite(x):
        raise ConfigError(f"{at}: {key} = {word!r}: expected a finite number", key=key,
                          value=word, expected="a finite number")
    if kind == "int":
        if not x.is_integer():
            raise ConfigError(f"{at}: {key} = {word!r}: expected an integer", key=key,
                              value=word, expected="an integer")
        return int(x)
    return x


# --------------------------------------------------------------------------------------------
# mapping
# --------------------------------------------------------------------------------------------

class _Mapper:
    def __init__(self, values, lines, where, base_dir):
        self.v = values
        self.lines = lines
        self.where = where
        self.base_dir = Path(base_dir) if base_dir is not None else None
        self.ignored: list[tuple[str, str]] = []
        self.notes: list[str] = []
        self.used: set[str] = set()

    def at(self, key) -> str:
        return f"{self.where}:{self.lines[key]}" if key in self.lines else self.where

    def error(self, key, message, expected):
        return ConfigError(f"{self.at(key)}: {key} = {self.v.get(key)!r}: {message}", key=key,
                           value=self.v.get(key), expected=expected)

    def get(self, key, default=None):
        if key in self.v:
            self.used.add(key)
            return self.v[key]
        return default

    def ignore(self, key, reason):
        if key in self.v:
            self.used.add(key)
            self.ignored.append((key, reason))
            _log.info("%s: GADGET parameter %s = %r ignored: %s", self.at(key), key,
                      self.v[key], reason)

    def choice(self, key, allowed: dict, default=None):
        val = self.get(key, default)
        if val is not None and val not in allowed:
            opts = ", ".join(f"{k} ({v})" for k, v in allowed.items())
            raise self.error(key, f"expected one of {opts}", f"one of {list(allowed)}")
        return val

    def path(self, word: str) -> Path:
        """``word`` against ``base_dir``, then made absolute (and normalised), so that the
        config, and the TOML of :meth:`GadgetParams.to_toml`, open the same file wherever they
        are loaded from. Without a ``base_dir`` (text parsed on its own) a relative path is
        kept as written."""
        p = Path(word).expanduser()
        if p.is_absolute():
            return Path(os.path.normpath(p))
        if self.base_dir is None:
            return p
        return Path(os.path.abspath(self.base_dir / p))


def _map(values, lines, where, source, base_dir) -> GadgetParams:
    m = _Mapper(values, lines, where, base_dir)
    cfg: dict[str, dict] = {}

    # -- comoving integration, periodic boundaries ----------------------------------------------
    comoving = m.choice("ComovingIntegrationOn", {0: "off", 1: "on"}, 0) == 1
    periodic = m.choice("PeriodicBoundariesOn", {0: "off", 1: "on"}, 0) == 1
    m.choice("TypeOfTimestepCriterion", {0: "dt = sqrt(2 eta eps / |a|)"}, 0)
    if comoving:
        cos: dict[str, Any] = {"enabled": True}
        for key, name in (("Omega0", "omega0"), ("OmegaLambda", "omega_lambda"),
                          ("OmegaBaryon", "omega_baryon"), ("HubbleParam", "hubble_param")):
            val = m.get(key)
            if val is not None:
                cos[name] = val
        cfg["cosmology"] = cos
        for key in _COMOVING_ONLY:
            if key.endswith("MaxPhys"):
                m.ignore(key, "treesph keeps softenings comoving (GADGET-2 uses "
                         "min(eps, eps_MaxPhys / a)): the two agree while a eps <= eps_MaxPhys")
    else:
        for key in _COMOVING_ONLY:
            m.ignore(key, "used only in comoving integration (ComovingIntegrationOn 1); kept "
                     "in .cosmology for snapshot headers" if not key.endswith("MaxPhys")
                     else "used only in comoving integration (ComovingIntegrationOn 1)")
    box = None
    if periodic:
        box = m.get("BoxSize")
        if box is None or not box > 0:
            raise m.error("BoxSize", "PeriodicBoundariesOn 1 needs BoxSize > 0", "> 0")
    else:
        m.ignore("BoxSize", "used only with periodic boundaries (PeriodicBoundariesOn 1)")
    for key, why in _BOOKKEEPING.items():
        m.ignore(key, why)

    # -- run, units ---------------------------------------------------------------------------
    if source is not None:
        cfg["run"] = {"name": Path(source).stem or "run"}
    units_cgs = {k: m.get(k) for k in ("UnitLength_in_cm", "UnitMass_in_g",
                                       "UnitVelocity_in_cm_per_s") if k in values}
    cfg["units"] = _map_units(m, units_cgs)

    # -- initial conditions -------------------------------------------------------------------
    ic_format = m.choice("ICFormat", {1: "binary format 1", 2: "binary format 2", 3: "HDF5"})
    if ic_format is not None:
        m.ignore("ICFormat", "the IC file's format is detected from the file")
    types_present = None
    ic = m.get("InitCondFile")
    if ic is not None:
        if ic_format == 3 and not ic.endswith(".hdf5"):
            ic += ".hdf5"  # GADGET-2 opens "<InitCondFile>.hdf5" for ICFormat 3
        cfg["ics"] = {"type": "file", "file": str(m.path(ic))}  # as the reader will open it
        types_present = _types_in(m.path(ic))
        if types_present is None:
            m.notes.append(f"the IC file {ic!r} could not be read here, so the particle types "
                           "present are unknown")

    # -- gravity ------------------------------------------------------------------------------
    grav: dict[str, Any] = {"enabled": True, "method": "tree", "kernel": "spline"}
    theta = m.get("ErrTolTheta")
    if theta is not None:
        grav["theta"] = theta
    crit = m.choice("TypeOfOpeningCriterion", {0: "geometric", 1: "relative"})
    if crit is not None:
        grav["criterion"] = "geometric" if crit == 0 else "relative"
    alpha = m.get("ErrTolForceAcc")
    if alpha is not None:
        grav["alpha"] = alpha
    soft = tuple(float(m.get(k, 0.0)) for k in _SOFTENING_KEYS)
    for key, eps in zip(_SOFTENING_KEYS, soft):
        if eps < 0:
            raise m.error(key, "a softening length must be >= 0", ">= 0")
    given = [k for k in _SOFTENING_KEYS if k in values]
    if given:
        grav["softening"] = _pick_softening(m, soft, types_present)
        if len({soft[t] for t in (types_present or range(6))}) > 1:
            grav["softening_by_type"] = list(soft)
    if box is not None:
        grav["box"] = box
    cfg["gravity"] = grav

    # -- time stepping ------------------------------------------------------------------------
    ts: dict[str, Any] = {"mode": "block"}
    for key, name in (("TimeBegin", "t_begin"), ("TimeMax", "t_end"),
                      ("MaxSizeTimestep", "dt_max"), ("ErrTolIntAccuracy", "eta")):
        val = m.get(key)
        if val is not None:
            ts[name] = val
    dt_min = m.get("MinSizeTimestep")
    if dt_min is not None and dt_min < 0:
        raise m.error("MinSizeTimestep", "must be >= 0", ">= 0")
    if dt_min and "dt_max" in ts and ts["dt_max"] > 0:
        # treesph's smallest bin is dt_max 2**-max_bins (default 30 bins); deepen the
        # hierarchy if GADGET's floor lies below it, up to the config's 60.
        need = math.ceil(math.log2(ts["dt_max"] / dt_min)) if dt_min < ts["dt_max"] else 0
        if need > 30:
            ts["max_bins"] = min(need, 60)
        ts["dt_min"] = dt_min
    cfg["timestepping"] = ts

    # -- output -------------------------------------------------------------------------------
    out: dict[str, Any] = {}
    out_dir = m.get("OutputDir")
    if out_dir is not None:
        out["dir"] = out_dir
    base = m.get("SnapshotFileBase")
    if base is not None:
        out["snapshot_base"] = base
    out.update(_output_times(m, ts, comoving))
    cfg["output"] = out

    hydro = _map_hydro(m, cfg["units"], units_cgs)
    if hydro and box is not None:
        hydro["box"] = [box, box, box]

    unused = [k for k in values if k not in m.used and k not in {i for i, _ in m.ignored}]
    if unused:  # a key in GADGET2_KEYS that the mapping forgot: a bug here, not the user's
        raise AssertionError(f"gadget_params: keys not mapped: {unused}")
    cosmology = {k: values[k] for k in ("Omega0", "OmegaLambda", "OmegaBaryon", "HubbleParam",
                                        "BoxSize") if k in values}
    cfg = {k: v for k, v in cfg.items() if v or k in ("gravity", "timestepping")}
    return GadgetParams(source=source, values=dict(values), ignored=m.ignored, notes=m.notes,
                        softening_by_type=soft, types_present=types_present,
                        cosmology=cosmology, units_cgs=units_cgs, hydro=hydro, _config=cfg)


def _map_units(m: _Mapper, units_cgs: dict) -> dict:
    """GADGET's cgs unit numbers (+ GravityConstantInternal) -> a [units] section."""
    from .units import UnitSystem

    G_int = m.get("GravityConstantInternal", 0.0)
    if G_int < 0:
        raise m.error("GravityConstantInternal", "must be >= 0 (0: G from the units)", ">= 0")
    for key, val in units_cgs.items():
        if not val > 0:
            raise m.error(key, "a unit must be > 0", "> 0")
    if len(units_cgs) not in (0, 3):
        missing = [k for k in ("UnitLength_in_cm", "UnitMass_in_g", "UnitVelocity_in_cm_per_s")
                   if k not in units_cgs]
        raise ConfigError(f"{m.where}: the unit system needs all of UnitLength_in_cm, "
                          f"UnitMass_in_g and UnitVelocity_in_cm_per_s; missing "
                          f"{', '.join(missing)}", key=missing[0], value=None,
                          expected="all three unit keys")
    if not units_cgs:
        if G_int:
            return {"G": G_int}
        m.notes.append("no Unit* keys: a dimensionless run with G = 1")
        return {}
    spec = {"length": f"{units_cgs['UnitLength_in_cm']!r} cm",
            "mass": f"{units_cgs['UnitMass_in_g']!r} g",
            "velocity": f"{units_cgs['UnitVelocity_in_cm_per_s']!r} cm / s"}
    implied = UnitSystem(spec["length"], spec["mass"], spec["velocity"]).G
    if not G_int:
        gadget = _GADGET2_G_CGS * units_cgs["UnitMass_in_g"] / (
            units_cgs["UnitLength_in_cm"] * units_cgs["UnitVelocity_in_cm_per_s"] ** 2)
        m.notes.append(f"G in code units = {implied:.7g} from astropy.constants.G; GADGET-2's "
                       f"G = 6.672e-8 cgs gives {gadget:.7g} for the same units (relative "
                       f"difference {implied / gadget - 1:.2e})")
        return spec
    if abs(G_int - implied) <= 1e-10 * implied:  # the config's own G-match tolerance
        return spec
    # GADGET then uses G_int with these units (e.g. gassphere: all units 1 cm/g/(cm/s) and
    # G = 1). treesph cannot hold units and a G they contradict: run dimensionless.
    m.notes.append(
        f"GravityConstantInternal = {G_int!r} contradicts the unit system (which implies "
        f"G = {implied:.6g}); the run is dimensionless with G = {G_int!r} and the unit "
        "numbers are kept in .units_cgs only")
    return {"G": G_int}


def _types_in(path: Path) -> tuple | None:
    """The particle types with particles in an IC file (GADGET binary or HDF5), or None."""
    from .io.gadget_binary import gadget_binary_kind, read_gadget_header

    try:
        p = path if path.exists() else Path(str(path) + ".0")
        if not p.exists():
            return None
        if gadget_binary_kind(p) is not None:
            hdr = read_gadget_header(p)
            total = [int(a) + (int(b) << 32) for a, b in
                     zip(hdr["NumPart_Total"], hdr["NumPart_Total_HighWord"])]
            if not any(total):
                total = [int(x) for x in hdr["NumPart_ThisFile"]]
            return tuple(t for t in range(6) if total[t] > 0)
        import h5py

        if h5py.is_hdf5(p):
            with h5py.File(p, "r") as f:
                n = f["Header"].attrs["NumPart_Total"]
                return tuple(t for t in range(6) if int(n[t]) > 0)
    except (OSError, ValueError, KeyError):
        return None
    return None


def _pick_softening(m: _Mapper, soft: tuple, types_present) -> float:
    names = {0: "gas", 1: "halo", 2: "disk", 3: "bulge", 4: "stars", 5: "boundary"}
    types = types_present if types_present else tuple(range(6))
    eps = {t: soft[t] for t in types}
    chosen = max(eps.values())
    if len(set(eps.values())) > 1:
        shown = ", ".join(f"{names[t]} {eps[t]:g}" for t in types)
        scope = "the types in the IC file" if types_present else "all types (IC file unread)"
        m.notes.append(
            f"per-type softenings ({shown}) differ: gravity.softening_by_type carries them "
            "(each pair softened with the larger eps of its two particles, as GADGET-2 does); "
            f"gravity.softening = {chosen:g}, the largest among {scope}, is kept as the "
            "fallback")
    return chosen


def _output_times(m: _Mapper, ts: dict, comoving: bool = False) -> dict:
    """The snapshot times GADGET-2 writes: the list (OutputListOn 1) or TimeOfFirstSnapshot +
    k TimeBetSnapshot from TimeBegin on, then a last one at TimeMax. In comoving runs the
    interval is a factor: a_k = TimeOfFirstSnapshot * TimeBetSnapshot^k (GADGET-2's
    find_next_outputtime)."""
    on = m.choice("OutputListOn", {0: "off", 1: "on"}, 0)
    t0, t1 = ts.get("t_begin", 0.0), ts.get("t_end")
    if on == 1:
        m.ignore("TimeBetSnapshot", "OutputListOn 1: the output list gives the times")
        m.ignore("TimeOfFirstSnapshot", "OutputListOn 1: the output list gives the times")
        name = m.get("OutputListFilename")
        if name is None:
            raise m.error("OutputListOn", "OutputListOn 1 needs OutputListFilename",
                          "OutputListFilename")
        times = _read_output_list(m, m.path(name))
    else:
        m.ignore("OutputListFilename", "not used with OutputListOn 0")
        dt = m.get("TimeBetSnapshot")
        first = m.get("TimeOfFirstSnapshot", t0)
        if dt is None or t1 is None:
            return {}
        if comoving:
            if not dt > 1:
                raise m.error("TimeBetSnapshot", "in comoving runs the factor between "
                              "snapshot scale factors must be > 1", "> 1")
            if not first > 0:
                raise m.error("TimeOfFirstSnapshot", "must be a scale factor > 0", "> 0")
            times = []
            k = 0
            while first * dt ** k <= t1 * (1 + _SAME_TIME_RTOL) and len(times) <= _MAX_OUTPUTS:
                a_k = first * dt ** k
                if a_k >= t0 * (1 - _SAME_TIME_RTOL):
                    times.append(min(max(a_k, t0), t1))
                k += 1
            if len(times) > _MAX_OUTPUTS:
                raise m.error("TimeBetSnapshot", f"gives more than {_MAX_OUTPUTS} snapshots "
                              "up to TimeMax", f"at most {_MAX_OUTPUTS} snapshots")
            if not times or abs(times[-1] - t1) > _SAME_TIME_RTOL * max(abs(t1), 1.0):
                times.append(t1)
            return {"times": times}
        if not dt > 0:
            raise m.error("TimeBetSnapshot", "must be > 0", "> 0")
        k0 = max(0, math.ceil((t0 - first) / dt - _COUNT_SLACK))  # GADGET skips t < TimeBegin
        n = math.floor((t1 - first) / dt + _COUNT_SLACK) - k0 + 1
        if n > _MAX_OUTPUTS:
            raise m.error("TimeBetSnapshot", f"gives {n} snapshots up to TimeMax; at most "
                          f"{_MAX_OUTPUTS}", f"at most {_MAX_OUTPUTS} snapshots")
        times = [min(max(first + k * dt, t0), t1) for k in range(k0, k0 + max(n, 0))]
        if not times or abs(times[-1] - t1) > _SAME_TIME_RTOL * max(abs(t1), 1.0):
            times.append(t1)  # GADGET-2 writes a last snapshot at TimeMax
        else:
            return {"interval": dt, "first": times[0]}
    if t1 is not None:
        times = [t for t in times if t0 <= t <= t1]
        if not times or abs(times[-1] - t1) > _SAME_TIME_RTOL * max(abs(t1), 1.0):
            times.append(t1)
    return {"times": times}


def _read_output_list(m: _Mapper, path: Path) -> list[float]:
    if not path.is_file():
        raise m.error("OutputListFilename", f"the output list {str(path)!r} does not exist",
                      "an existing file")
    times = []
    for lineno, raw in enumerate(path.read_text().splitlines(), start=1):
        words = raw.split()
        if not words or words[0].startswith("%"):
            continue
        try:
            times.append(float(words[0]))
        except ValueError:
            raise ConfigError(f"{path}:{lineno}: {words[0]!r} is not an output time",
                              key="OutputListFilename", value=raw,
                              expected="one number per line") from None
    return sorted(set(times))


def _map_hydro(m: _Mapper, units_sec: dict, units_cgs: dict) -> dict:
    keys = {"CourantFac": "courant", "DesNumNgb": "n_ngb",
            "MaxNumNgbDeviation": "n_ngb_tolerance", "ArtBulkViscConst": "alpha_visc",
            "InitGasTemp": "init_temperature_K", "MinGasTemp": "min_temperature_K",
            "MinGasHsmlFractional": "min_h_over_softening"}
    hydro: dict[str, Any] = {}
    for key, name in keys.items():
        val = m.get(key)
        if val is None:
            continue
        if val < 0:
            raise m.error(key, "must be >= 0", ">= 0")
        hydro[name] = val
    if not hydro:
        return {}
    hydro = {"h_definition": "support_radius", **hydro}
    if "n_ngb" in hydro:
        if not hydro["n_ngb"] > 0:
            raise m.error("DesNumNgb", "must be > 0", "> 0")
        hydro["eta"] = (3.0 * hydro["n_ngb"] / (4.0 * math.pi)) ** (1.0 / 3.0)
    dimensional = {"length", "mass", "velocity"} <= set(units_sec)
    for tkey, ukey in (("init_temperature_K", "init_u"), ("min_temperature_K", "min_u")):
        T = hydro.get(tkey)
        if T:
            hydro[ukey] = _u_of_T(T, units_cgs) if dimensional else None
            if not dimensional:
                m.notes.append(f"{tkey} = {T!r} K cannot be turned into u without physical "
                               "units (the run is dimensionless)")
    return hydro


def _u_of_T(T: float, units_cgs: dict) -> float:
    """u = k T / ((gamma - 1) mu m_p) in code units, GADGET-2's way (gamma = 5/3; mu of fully
    ionised gas above 1e4 K, of neutral gas below, hydrogen mass fraction 0.76)."""
    import astropy.constants as const

    X = _HYDROGEN_MASSFRAC
    mu = 4.0 / (8.0 - 5.0 * (1.0 - X)) if T > 1.0e4 else 4.0 / (1.0 + 3.0 * X)
    u_cgs = const.k_B.cgs.value * T / ((5.0 / 3.0 - 1.0) * mu * const.m_p.cgs.value)
    return u_cgs / units_cgs["UnitVelocity_in_cm_per_s"] ** 2
