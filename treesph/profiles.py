"""Radial and cylindrical profiles of particle data (numpy histograms; no Numba needed).

:func:`radial_profile` bins particles in spherical shells r_i <= |x - c| < r_{i+1} about a
centre c, :func:`cylindrical_profile` in annuli R_i <= R < R_{i+1} about an axis through c
(R the distance from the axis, z the height along it). Per bin (:class:`Profile`):

- ``count`` (particles), ``mass`` (sum m) and ``enclosed_mass`` M(< r_{i+1}), which counts
  every particle inside the bin's outer edge, those inside r_min too;
- ``density``: for shells, the bin's mass over the shell volume (4 pi / 3)(r_{i+1}^3 - r_i^3);
  for annuli, the surface density Sigma = mass / (pi (R_{i+1}^2 - R_i^2));
- for a field A (``values``): the weighted mean sum w A / sum w, and the weighted median and
  16/84 percentiles (the smallest A whose cumulative weight within the bin reaches the
  fraction q of the bin's weight: the inverse of the empirical CDF, no interpolation;
  unweighted, numpy's ``method="inverted_cdf"``). ``weights="mass"`` (w = m), ``"volume"``
  (w = m / rho, or h^3 when only h is given) or None (w = 1);
- with velocities: the mean radial velocity v_r = v . r_hat (shells), or the mean rotation
  velocity v_phi = v . (a x R_hat), the radial v_R and the scale height
  z_rms = sqrt(sum m z^2 / sum m) (annuli; a the unit axis), all mass-weighted, velocities
  taken relative to ``vcentre`` (default: the centre-of-mass velocity of all the particles).

Bins: ``bins`` edges given, or a number of logarithmic (``log=True``) or linear bins from
``r_min`` (default: the smallest positive radius for log bins, else 0) to ``r_max`` (default:
the largest radius); r = r_max is in the last bin. Log bins are centred at the geometric mean
of their edges, linear ones at the middle. Empty bins hold NaN means and percentiles.

:func:`profile_snapshot` profiles a snapshot (``treesph profile SNAPSHOT``) with astropy units
from the snapshot's unit system, and writes a PNG and a JSON file.
"""

from __future__ import annotations

import json
import logging
import math
import os
from dataclasses import dataclass

import numpy as np

__all__ = ["Profile", "radial_profile", "cylindrical_profile", "profile_snapshot",
           "plot_profile"]

_log = logging.getLogger("treesph")

_PERCENTILES = (0.16, 0.5, 0.84)
_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


@dataclass(frozen=True)
class Profile:
    """A binned profile: arrays of one entry per bin (``edges`` has one more).

    ``kind`` is "radial" or "cylindrical"; ``density`` is the shell density (radial) or the
    surface density Sigma (cylindrical). ``mean``, ``median``, ``p16``, ``p84`` are None
    without a field; ``v_r`` (radial), ``v_phi``, ``v_R``, ``scale_height`` (cylindrical) are
    None without velocities (``scale_height`` needs none). ``centre`` and ``axis`` (unit
    vector, cylindrical only) give the frame; ``weights`` the weighting of the field.
    """

    kind: str
    edges: np.ndarray
    centres: np.ndarray
    count: np.ndarray
    mass: np.ndarray
    enclosed_mass: np.ndarray
    density: np.ndarray
    centre: np.ndarray
    weights: str | None = None
    mean: np.ndarray | None = None
    median: np.ndarray | None = None
    p16: np.ndarray | None = None
    p84: np.ndarray | None = None
    v_r: np.ndarray | None = None
    v_phi: np.ndarray | None = None
    v_R: np.ndarray | None = None
    scale_height: np.ndarray | None = None
    axis: np.ndarray | None = None

    @property
    def n_bins(self) -> int:
        return int(self.centres.size)

    def as_dict(self) -> dict:
        """Plain lists (NaN as None) for JSON."""
        out = {}
        for k in ("kind", "weights"):
            out[k] = getattr(self, k)
        for k in ("edges", "centres", "count", "mass", "enclosed_mass", "density", "centre",
                  "mean", "median", "p16", "p84", "v_r", "v_phi", "v_R", "scale_height",
                  "axis"):
            v = getattr(self, k)
            out[k] = None if v is None else _jsonable(v)
        return out


def _jsonable(a):
    a = np.asarray(a)
    if a.dtype.kind in "iu":
        return a.tolist()
    return [None if not math.isfinite(x) else float(x) for x in a.ravel().tolist()] \
        if a.ndim == 1 else [_jsonable(r) for r in a]


# ------------------------------------------------------------------------------ validation

def _array(name, a, shape_tail=(), *, positive=False, n=None):
    try:
        arr = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected an array of numbers, got {type(a).__name__}") \
            from None
    if arr.ndim != 1 + len(shape_tail) or arr.shape[1:] != tuple(shape_tail):
        want = "(N,)" if not shape_tail else f"(N, {', '.join(map(str, shape_tail))})"
        raise ValueError(f"{name}: expected shape {want}, got {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise ValueError(f"{name}: expected {n} entries (one per particle), got {arr.shape[0]}")
    bad = ~np.isfinite(arr)
    if bad.any():
        i = int(np.argwhere(bad)[0][0])
        raise ValueError(f"{name}: entry {i} is not finite ({arr.reshape(len(arr), -1)[i]})")
    if positive and np.any(arr <= 0):
        i = int(np.argmin(arr))
        raise ValueError(f"{name}: must be > 0, entry {i} is {arr[i]}")
    return arr


def _vector(name, v, default):
    if v is None:
        return default
    arr = np.asarray(v, dtype=np.float64)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected 3 finite numbers, got {v!r}")
    return arr


def _edges(r, bins, r_min, r_max, log):
    if isinstance(bins, (int, np.integer)) and not isinstance(bins, bool):
        nb = int(bins)
        if nb < 1:
            raise ValueError(f"bins: need at least 1 bin, got {bins}")
        pos = r[r > 0]
        if r_max is None:
            if r.size == 0 or not np.any(r > 0):
                raise ValueError("r_max: every particle is at the centre; give r_max")
            r_max = float(r.max())
        if r_min is None:
            r_min = float(pos.min()) if log else 0.0
            if log and r_min >= r_max:
                raise ValueError(f"r_min: the smallest positive radius {r_min} is not below "
                                 f"r_max = {r_max}; give r_min")
        r_min, r_max = float(r_min), float(r_max)
        if not (math.isfinite(r_min) and math.isfinite(r_max)):
            raise ValueError(f"r_min, r_max: must be finite, got {r_min}, {r_max}")
        if r_min < 0:
            raise ValueError(f"r_min: must be >= 0, got {r_min}")
        if not r_max > r_min:
            raise ValueError(f"r_max: must be > r_min = {r_min}, got {r_max}")
        if log:
            if r_min <= 0:
                raise ValueError(f"r_min: log bins need r_min > 0, got {r_min} (or log=False)")
            return np.geomspace(r_min, r_max, nb + 1), True
        return np.linspace(r_min, r_max, nb + 1), False
    if r_min is not None or r_max is not None:
        raise ValueError("bins: give either bin edges or r_min/r_max with a number of bins")
    try:
        e = np.asarray(bins, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"bins: expected a number of bins or an array of edges, got {bins!r}") \
            from None
    if e.ndim != 1 or e.size < 2:
        raise ValueError(f"bins: edges must be a 1-D array of >= 2 radii, got shape {e.shape}")
    if not np.all(np.isfinite(e)) or e[0] < 0 or np.any(np.diff(e) <= 0):
        raise ValueError("bins: edges must be finite, >= 0 and strictly increasing")
    geometric = bool(e[0] > 0 and log)
    return e, geometric


def _bin_index(r, edges):
    nb = edges.size - 1
    idx = np.searchsorted(edges, r, side="right") - 1
    idx[r == edges[-1]] = nb - 1  # r_max belongs to the last bin
    ok = (idx >= 0) & (idx < nb)
    return idx, ok


def _weights(weights, mass, h, rho, n):
    if weights is None:
        return np.ones(n)
    if weights == "mass":
        return mass
    if weights == "volume":
        if rho is not None:
            return mass / _array("rho", rho, positive=True, n=n)
        if h is not None:
            return _array("h", h, positive=True, n=n) ** 3  # m / rho ~ h^3 (fixed mass in h)
        raise ValueError("weights: 'volume' needs rho (m / rho) or h (h^3) per particle")
    raise ValueError(f"weights: expected 'mass', 'volume' or None, got {weights!r}")


def _weighted_stats(idx, ok, values, w, nb):
    """Per-bin weighted mean and inverse-CDF percentiles (16, 50, 84)."""
    b, v, ww = idx[ok], values[ok], w[ok]
    wsum = np.bincount(b, weights=ww, minlength=nb)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.bincount(b, weights=ww * v, minlength=nb) / wsum
    cnt = np.bincount(b, minlength=nb)
    order = np.lexsort((v, b))
    bs, vs, ws = b[order], v[order], ww[order]
    cw = np.cumsum(ws)
    starts = np.searchsorted(bs, np.arange(nb), side="left")
    ends = starts + cnt
    has = cnt > 0
    out = []
    for q in _PERCENTILES:
        res = np.full(nb, np.nan)
        if has.any():
            s, e = starts[has], ends[has]
            base = cw[s] - ws[s]
            total = cw[e - 1] - base  # from the same cumulative sum: no round-off mismatch
            k = np.searchsorted(cw, base + q * total, side="left")
            res[has] = vs[np.clip(k, s, e - 1)]
        out.append(res)
    mean[~has] = np.nan
    return mean, out[0], out[1], out[2]


def _frame(pos, mass, vel, centre, vcentre):
    n = pos.shape[0]
    c = _vector("centre", centre, None)
    if c is None:
        c = mass @ pos / mass.sum()
    v = None
    if vel is not None:
        vel = _array("vel", vel, (3,), n=n)
        vc = _vector("vcentre", vcentre, None)
        if vc is None:
            vc = mass @ vel / mass.sum()
        v = vel - vc
    return pos - c, c, v


def _common(pos, mass, values, weights, h, rho):
    pos = _array("pos", pos, (3,))
    n = pos.shape[0]
    if n == 0:
        raise ValueError("pos: no particles to profile")
    mass = _array("mass", mass, positive=True, n=n)
    vals = None if values is None else _array("values", values, n=n)
    w = _weights(weights, mass, h, rho, n) if vals is not None else None
    return pos, mass, vals, w


def _binned(kind, r, mass, edges, geometric, shell, vals, w):
    nb = edges.size - 1
    idx, ok = _bin_index(r, edges)
    count = np.bincount(idx[ok], minlength=nb)
    bmass = np.bincount(idx[ok], weights=mass[ok], minlength=nb)
    inner = float(mass[r < edges[0]].sum())
    enclosed = inner + np.cumsum(bmass)
    centres = np.sqrt(edges[1:] * edges[:-1]) if geometric else 0.5 * (edges[1:] + edges[:-1])
    stats = (None,) * 4
    if vals is not None:
        stats = _weighted_stats(idx, ok, vals, w, nb)
    return idx, ok, dict(kind=kind, edges=edges, centres=centres, count=count, mass=bmass,
                         enclosed_mass=enclosed, density=bmass / shell, mean=stats[0],
                         p16=stats[1], median=stats[2], p84=stats[3])


def _mass_mean(idx, ok, q, mass, nb):
    s = np.bincount(idx[ok], weights=mass[ok], minlength=nb)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.bincount(idx[ok], weights=(mass * q)[ok], minlength=nb) / s
    out[s == 0] = np.nan
    return out


# ------------------------------------------------------------------------------ profiles

def radial_profile(pos, mass, values=None, *, centre=None, bins=32, r_min=None, r_max=None,
                   log: bool = True, weights: str | None = "mass", h=None, rho=None,
                   vel=None, vcentre=None) -> Profile:
    """Spherical-shell profile about ``centre`` (default: the centre of mass).

    Parameters
    ----------
    pos : (N, 3) positions; mass : (N,) masses (> 0).
    values : (N,) field to average per shell (optional).
    bins : number of bins (log or linear from r_min to r_max) or an array of edges.
    r_min, r_max : range (defaults: the smallest positive radius for log bins, else 0; the
        largest radius). Particles inside r_min count in ``enclosed_mass`` only.
    weights : "mass", "volume" (m / rho with ``rho``, else h^3 with ``h``) or None.
    vel, vcentre : velocities, for the mass-weighted mean radial velocity ``v_r``
        (relative to ``vcentre``, default the centre-of-mass velocity).

    Returns a :class:`Profile` whose ``density`` is mass / shell volume.
    """
    pos, mass, vals, w = _common(pos, mass, values, weights, h, rho)
    x, c, v = _frame(pos, mass, vel, centre, vcentre)
    r = np.sqrt(np.einsum("ij,ij->i", x, x))
    edges, geometric = _edges(r, bins, r_min, r_max, log)
    shell = (4.0 * math.pi / 3.0) * (edges[1:] ** 3 - edges[:-1] ** 3)
    idx, ok, d = _binned("radial", r, mass, edges, geometric, shell, vals, w)
    vr = None
    if v is not None:
        vr_i = np.einsum("ij,ij->i", x, v) / np.where(r > 0, r, 1.0)  # 0 at the centre
        vr = _mass_mean(idx, ok, vr_i, mass, edges.size - 1)
    return Profile(centre=c, weights=weights if vals is not None else None, v_r=vr, **d)


def _axis_vector(axis, x, mass, v):
    if isinstance(axis, str):
        key = axis.strip().lower()
        if key in _AXES:
            return np.array(_AXES[key])
        if key in ("l", "angmom", "angular_momentum"):
            if v is None:
                raise ValueError("axis: 'L' (the angular momentum direction) needs vel")
            L = (mass[:, None] * np.cross(x, v)).sum(axis=0)
            norm = float(np.linalg.norm(L))
            if not norm > 0:
                raise ValueError("axis: the particles have no net angular momentum")
            return L / norm
        raise ValueError(f"axis: expected 'x', 'y', 'z', 'L' or a 3-vector, got {axis!r}")
    a = _vector("axis", axis, None)
    norm = float(np.linalg.norm(a))
    if not norm > 0:
        raise ValueError(f"axis: the zero vector has no direction ({axis!r})")
    return a / norm


def cylindrical_profile(pos, mass, values=None, *, centre=None, axis="z", bins=32,
                        r_min=None, r_max=None, log: bool = True,
                        weights: str | None = "mass", h=None, rho=None, vel=None,
                        vcentre=None, z_max=None) -> Profile:
    """Annulus profile about the line through ``centre`` along ``axis``, for discs.

    ``axis``: "x", "y", "z", a 3-vector, or "L" (the direction of the particles' total
    angular momentum about ``centre``; needs ``vel``). R = distance from the axis,
    z = height along it; ``z_max`` keeps only |z| <= z_max. The :class:`Profile` holds the
    surface density Sigma(R) (``density``: mass / annulus area), the mass-weighted rms height
    ``scale_height``, and with ``vel`` the mass-weighted mean rotation velocity ``v_phi``
    (positive for rotation counter-clockwise about ``axis``) and radial velocity ``v_R``;
    other arguments as in :func:`radial_profile`.
    """
    pos, mass, vals, w = _common(pos, mass, values, weights, h, rho)
    x, c, v = _frame(pos, mass, vel, centre, vcentre)
    a = _axis_vector(axis, x, mass, v)
    z = x @ a
    if z_max is not None:  # a slab: everything below, the enclosed mass too, is within it
        zm = float(z_max)
        if not zm > 0:
            raise ValueError(f"z_max: must be > 0, got {z_max!r}")
        keep = np.abs(z) <= zm
        if not keep.any():
            raise ValueError(f"z_max: no particle has |z| <= {zm}")
        x, z, mass = x[keep], z[keep], mass[keep]
        v = None if v is None else v[keep]
        vals = None if vals is None else vals[keep]
        w = None if w is None else w[keep]
    xr = x - z[:, None] * a[None, :]
    R = np.sqrt(np.einsum("ij,ij->i", xr, xr))
    edges, geometric = _edges(R, bins, r_min, r_max, log)
    area = math.pi * (edges[1:] ** 2 - edges[:-1] ** 2)
    idx, ok, d = _binned("cylindrical", R, mass, edges, geometric, area, vals, w)
    nb = edges.size - 1
    zrms = np.sqrt(_mass_mean(idx, ok, z * z, mass, nb))
    vphi = vR = None
    if v is not None:
        Rs = np.where(R > 0, R, 1.0)
        rhat = xr / Rs[:, None]  # zero on the axis itself
        phat = np.cross(a[None, :], rhat)
        vphi = _mass_mean(idx, ok, np.einsum("ij,ij->i", v, phat), mass, nb)
        vR = _mass_mean(idx, ok, np.einsum("ij,ij->i", v, rhat), mass, nb)
    return Profile(centre=c, axis=a, weights=weights if vals is not None else None,
                   v_phi=vphi, v_R=vR, scale_height=zrms, **d)


# ------------------------------------------------------------------------------ snapshots

_SPECIAL = {
    "density": "density", "rho": "density", "sigma": "density", "surface_density": "density",
    "enclosed_mass": "enclosed_mass", "mass": "enclosed_mass", "m_enc": "enclosed_mass",
    "v_r": "v_r", "vr": "v_r", "v_phi": "v_phi", "vphi": "v_phi", "v_rot": "v_phi",
    "v_cyl_r": "v_R", "v_R": "v_R", "scale_height": "scale_height", "h_z": "scale_height",
    "z_rms": "scale_height", "count": "count", "sph_density": "sph_density",
}


def _special(field: str):
    key = field.strip()
    if key in _SPECIAL:
        return _SPECIAL[key]
    return _SPECIAL.get(key.lower())


def profile_snapshot(path, *, field: str = "density", kind: str = "radial", bins=32,
                     r_min=None, r_max=None, log: bool = True, centre=None, axis="z",
                     ptype=None, weights: str | None = "mass", z_max=None, out=None,
                     json_out=None, title: str | None = None, dpi: int = 120):
    """Profile a snapshot's particles and optionally write a PNG (``out``) and JSON.

    ``field``: "density" (shell density, or for ``kind="cylindrical"`` the surface density
    Sigma, from the binned mass), "enclosed_mass", "v_r", "v_phi", "v_R", "scale_height",
    "count", "sph_density" (the gas's Density dataset, averaged), or any dataset of the chosen
    particles (case-insensitive, "Velocities_z" for a component), averaged with ``weights``
    and shown with its 16-84 percentile band. ``centre`` (default: the centre of mass),
    ``r_min``, ``r_max``, ``z_max`` take numbers in code units, strings ("10 kpc") or astropy
    Quantities, as for :func:`treesph.render.render_snapshot`; ``ptype`` the same choices
    (default: gas if present, else every type). Values are shown in units from the snapshot's
    unit system (dimensionless runs: code units).

    Returns (profile in code units, info) where info holds ``x``, ``y`` (astropy Quantities of
    the bin centres and the plotted value), ``label`` and the snapshot time.
    """
    import astropy.units as u

    from .io import read_snapshot
    from .render import _NICE_LENGTHS, _NICE_MASSES, _nice, _parse_length, _resolve_field, \
        _select_types

    if kind not in ("radial", "cylindrical"):
        raise ValueError(f"kind: expected 'radial' or 'cylindrical', got {kind!r}")
    if not isinstance(field, str) or not field.strip():
        raise ValueError(f"field: expected a name, got {field!r}")
    for target in (out, json_out):
        if target is not None:
            folder = os.path.dirname(os.path.abspath(os.fspath(target)))
            if not os.path.isdir(folder):
                raise FileNotFoundError(f"profile: output folder {folder!r} does not exist")
    snap = read_snapshot(path)
    parts = _select_types(snap, ptype)
    dimless = snap.dimensionless
    cu = snap.units
    unit_length = None if dimless else u.Unit(cu["UnitLength_in_cm"] * u.cm)

    def cat(name):
        return np.concatenate([np.asarray(pt.raw(name), dtype=np.float64) for pt in parts])

    pos, mass, vel = cat("Coordinates"), cat("Masses"), cat("Velocities")
    special = _special(field)
    values = None
    name = special
    field_unit = u.dimensionless_unscaled
    if special == "sph_density":
        if not all("Density" in pt.fields for pt in parts):
            raise ValueError("field: 'sph_density' needs the Density dataset (gas)")
        values, name = cat("Density"), "Density"
        field_unit = parts[0].unit("Density")
    elif special is None:
        ds, comp = _resolve_field(parts, field)
        chunks = []
        for pt in parts:
            arr = np.asarray(pt.raw(ds), dtype=np.float64)
            if comp is not None:
                arr = arr[:, comp]
            elif arr.ndim != 1:
                raise ValueError(f"field: {ds} is a vector; name a component, e.g. {ds}_x")
            chunks.append(arr)
        values = np.concatenate(chunks)
        field_unit = parts[0].unit(ds)
        name = ds if comp is None else f"{ds}_{'xyz'[comp]}"
    if special in ("v_phi", "v_R", "scale_height") and kind != "cylindrical":
        raise ValueError(f"field: {field!r} is a cylindrical quantity; use kind='cylindrical'")
    if special == "v_r" and kind != "radial":
        raise ValueError("field: 'v_r' is a radial quantity; use v_R for cylindrical profiles")

    def length(v, what):
        return None if v is None else float(_parse_length(v, what, unit_length, 1))

    c = None if centre is None else _parse_length(centre, "centre", unit_length, 3)
    if c is not None and np.shape(c) != (3,):
        raise ValueError(f"centre: expected 3 coordinates, got {centre!r}")
    rho = None
    if weights == "volume" and all("Density" in pt.fields for pt in parts):
        rho = cat("Density")
    h = cat("SmoothingLength") if all("SmoothingLength" in pt.fields for pt in parts) \
        else None
    common = dict(centre=c, bins=bins, r_min=length(r_min, "r_min"),
                  r_max=length(r_max, "r_max"), log=log, weights=weights, h=h, rho=rho,
                  vel=vel)
    if kind == "radial":
        prof = radial_profile(pos, mass, values, **common)
    else:
        prof = cylindrical_profile(pos, mass, values, axis=axis,
                                   z_max=length(z_max, "z_max"), **common)

    if dimless:
        L = M = code_L = code_M = code_V = V = u.dimensionless_unscaled
    else:
        L = _nice(cu["UnitLength_in_cm"], _NICE_LENGTHS, u.cm)
        M = _nice(cu["UnitMass_in_g"], _NICE_MASSES, u.g)
        code_L = unit_length
        code_M = u.Unit(cu["UnitMass_in_g"] * u.g)
        code_V = u.Unit(cu["UnitVelocity_in_cm_per_s"] * u.cm / u.s)
        V = u.km / u.s
    x = u.Quantity(prof.centres * _factor(code_L, L), L)
    spread = None
    if special == "density":
        p = 3 if kind == "radial" else 2
        y = u.Quantity(prof.density * _factor(code_M / code_L ** p, M / L ** p), M / L ** p)
        label = "density $\\rho$ (shells)" if p == 3 else "surface density $\\Sigma$"
    elif special == "enclosed_mass":
        y = u.Quantity(prof.enclosed_mass * _factor(code_M, M), M)
        label = "enclosed mass $M(<r)$" if kind == "radial" else "enclosed mass $M(<R)$"
        x = u.Quantity(prof.edges[1:] * _factor(code_L, L), L)
    elif special == "count":
        y = u.Quantity(prof.count.astype(float), u.dimensionless_unscaled)
        label = "particles per bin"
    elif special in ("v_r", "v_phi", "v_R"):
        y = u.Quantity(getattr(prof, special) * _factor(code_V, V), V)
        label = {"v_r": "radial velocity $v_r$", "v_phi": "rotation velocity $v_\\phi$",
                 "v_R": "radial velocity $v_R$"}[special]
    elif special == "scale_height":
        y = u.Quantity(prof.scale_height * _factor(code_L, L), L)
        label = "scale height $z_{rms}$"
    else:
        shown = field_unit
        if not dimless:
            for nice in (u.km / u.s, (u.km / u.s) ** 2):
                if field_unit.is_equivalent(nice):
                    shown = nice
                    break
            else:
                shown = field_unit.cgs
        f = _factor(field_unit, shown)
        y = u.Quantity(prof.mean * f, shown)
        spread = (u.Quantity(prof.p16 * f, shown), u.Quantity(prof.median * f, shown),
                  u.Quantity(prof.p84 * f, shown))
        label = f"{name} ({weights or 'unweighted'} mean)"
    info = {"x": x, "y": y, "spread": spread, "label": label, "field": field, "kind": kind,
            "time": snap.time, "path": snap.path, "snapshot": snap}
    if out is not None:
        plot_profile(prof, info, out, title=title, dpi=dpi)
    if json_out is not None:
        _write_json(json_out, prof, info)
    info.pop("snapshot")
    return prof, info


def _factor(a, b) -> float:
    import astropy.units as u

    if a == u.dimensionless_unscaled and b == u.dimensionless_unscaled:
        return 1.0
    return float(u.Unit(a).to(b))


def _unit_text(unit) -> str:
    import astropy.units as u

    if unit == u.dimensionless_unscaled:
        return "(code units)"
    return f"[{unit.to_string('latex_inline')}]"


def plot_profile(profile: Profile, info: dict, out, *, title=None, dpi: int = 120) -> str:
    """Write the PNG of :func:`profile_snapshot`'s result (atomically). Returns the path."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .render import _time_label

    x, y = info["x"], info["y"]
    xv, yv = np.asarray(x.value, float), np.asarray(y.value, float)
    ok = np.isfinite(yv) & (profile.count > 0 if info["field"] != "enclosed_mass" else True)
    fig = Figure(figsize=(6.4, 4.6))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    if info["spread"] is not None:
        lo, med, hi = (np.asarray(q.value, float) for q in info["spread"])
        ax.fill_between(xv[ok], lo[ok], hi[ok], color="C0", alpha=0.25,
                        label="16-84 percentiles")
        ax.plot(xv[ok], med[ok], "--", color="C0", lw=1, label="median")
        ax.plot(xv[ok], yv[ok], "-", color="k", lw=1.5, label="mean")
        ax.legend(fontsize=8)
    elif _special(info["field"]) == "density":
        err = yv / np.sqrt(np.maximum(profile.count, 1))  # Poisson: sigma_rho / rho = 1/sqrt(n)
        ax.errorbar(xv[ok], yv[ok], yerr=err[ok], fmt="o-", ms=3, lw=1.2, color="k",
                    elinewidth=0.8, capsize=0, label="binned mass / volume, Poisson errors")
        ax.legend(fontsize=8)
    else:
        ax.plot(xv[ok], yv[ok], "o-", ms=3, lw=1.2, color="k")
    if profile.centres.size > 1 and profile.edges[0] > 0 and \
            np.allclose(np.diff(np.log(profile.edges)), np.log(profile.edges[1] /
                                                                 profile.edges[0])):
        ax.set_xscale("log")
    pos = yv[ok]
    if pos.size and np.all(pos > 0) and pos.max() > 20 * pos.min():
        ax.set_yscale("log")
    rname = "r" if profile.kind == "radial" else "R"
    ax.set_xlabel(f"{rname} {_unit_text(x.unit)}")
    ax.set_ylabel(f"{info['label']} {_unit_text(y.unit)}")
    ax.grid(alpha=0.3, which="both")
    snap = info.get("snapshot")
    if title is None:
        title = os.path.basename(info["path"])
        if snap is not None:
            title += f"   {_time_label(snap)}"
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    out = os.fspath(out)
    tmp = f"{out}.tmp-{os.getpid()}"
    try:
        fig.savefig(tmp, format="png", dpi=dpi)
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return out


def _write_json(path, prof: Profile, info: dict) -> str:
    d = {"snapshot": info["path"], "time": info["time"], "field": info["field"],
         "kind": info["kind"], "label": info["label"],
         "x": _jsonable(info["x"].value), "x_unit": info["x"].unit.to_string(),
         "y": _jsonable(info["y"].value), "y_unit": info["y"].unit.to_string(),
         "profile_code_units": prof.as_dict()}
    if info["spread"] is not None:
        for k, q in zip(("p16", "median", "p84"), info["spread"]):
            d[f"y_{k}"] = _jsonable(q.value)
    path = os.fspath(path)
    tmp = f"{path}.tmp-{os.getpid()}"
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(d, fh, indent=1)
            fh.write("\n")
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path
