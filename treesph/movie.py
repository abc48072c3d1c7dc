"""Movie frames of a run: one PNG per snapshot on one fixed colour scale and one fixed frame.

``render_frames(OUTDIR)`` renders every ``OUTDIR/snapshot_NNN.hdf5`` with
:func:`treesph.render.render_snapshot` (projection or slice of a field) and writes
``frame_0000.png``, ``frame_0001.png``, ... — numbered for ffmpeg — plus ``frames.json`` (the
files, times, colour scale and the ffmpeg command). ``treesph movie OUTDIR`` calls it.

What makes the series a movie rather than a set of pictures:

- **one colour scale.** vmin/vmax are taken once — given, or from the first and last frames
  (``scale="ends"``, default; "first", "last", or "all" frames at the cost of a second
  rendering pass) — and used for every frame. Each frame autoscaled on its own would
  flicker, and a collapsing or expanding object would seem not to change at all. With a log
  scale vmin defaults to max(smallest positive pixel, 1e-6 vmax), render's rule;
- **one frame.** Width and centre are fixed by the first snapshot (render's default frame: the
  periodic box, or the central 99 % of the particles) unless given; ``follow="com"`` moves the
  centre with the chosen particles' centre of mass, ``follow=[id, ...]`` with the mass-weighted
  centre of those ParticleIDs, the width staying fixed;
- **one pixel size.** Every frame is drawn on a figure of exactly ``size`` pixels (even numbers:
  H.264's yuv420p needs them) with fixed axes positions, no tight bounding box;
- the time of each snapshot (and for a cosmological run the redshift and scale factor, with
  the cosmic time when Omega0 and HubbleParam say what it is) is written on the frame.

Every frame records its scale in its PNG text chunks (``treesph:vmin``, ``treesph:vmax``,
``treesph:unit``, ``treesph:time``, ``treesph:label``). Frames are written atomically; frames of
an earlier, longer series in the same folder are removed so that ffmpeg's ``%04d`` pattern
sees only this one. ``movie="run.gif"`` also writes an animated GIF with Pillow (a matplotlib
dependency), ``movie="run.mp4"`` an H.264 file when ``ffmpeg`` is on the PATH; neither is
required, and the ffmpeg command is always logged.
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np

__all__ = ["render_frames", "ffmpeg_command"]

_log = logging.getLogger("treesph")

# Axes placement in figure fractions: fixed, so that every frame has its image in the same
# pixels whatever its tick labels (left, bottom, width, height).
_AX_BOX = (0.11, 0.10, 0.70, 0.80)
_CB_BOX = (0.84, 0.10, 0.03, 0.80)
_FRAME_RE = re.compile(r"^frame_(\d+)\.png$")
_LOG_RANGE = 1e-6  # the same default log range as treesph.render


def ffmpeg_command(frame_dir, movie="movie.mp4", *, fps: int = 10, digits: int = 4) -> list[str]:
    """The ffmpeg command line that encodes ``frame_dir/frame_%0Nd.png`` as H.264."""
    return ["ffmpeg", "-y", "-framerate", str(int(fps)), "-i",
            os.path.join(os.fspath(frame_dir), f"frame_%0{digits}d.png"),
            "-c:v", "libx264", "-pix_fmt", "yuv420p", "-crf", "18", os.fspath(movie)]


def _snapshots(source, base):
    if isinstance(source, (str, os.PathLike)):
        from .track import snapshot_files

        try:
            return snapshot_files(source, base)
        except FileNotFoundError as exc:
            raise FileNotFoundError(str(exc).replace("track:", "movie:")) from None
    files = [Path(os.fspath(f)) for f in source]
    if not files:
        raise FileNotFoundError("movie: no snapshot files given")
    for f in files:
        if not f.is_file():
            raise FileNotFoundError(f"movie: snapshot {str(f)!r} does not exist")
    return files


def _positions(snap, ptype):
    from .render import _select_types

    parts = _select_types(snap, ptype)
    pos = np.concatenate([np.asarray(pt.raw("Coordinates"), dtype=np.float64) for pt in parts])
    mass = np.concatenate([np.asarray(pt.raw("Masses"), dtype=np.float64) for pt in parts])
    return pos, mass


def _follow_centre(snap, ptype, follow):
    if isinstance(follow, str):
        if follow.lower() != "com":
            raise ValueError(f"follow: expected 'com' or ParticleIDs, got {follow!r}")
        pos, mass = _positions(snap, ptype)
        return mass @ pos / mass.sum()
    want = np.unique(np.asarray(follow, dtype=np.uint64).ravel())
    if want.size == 0:
        raise ValueError("follow: no ParticleIDs given")
    xs, ms, found = [], [], 0
    for pt in snap:
        pid = np.asarray(pt.raw("ParticleIDs"), dtype=np.uint64)
        hit = np.isin(pid, want)
        if hit.any():
            xs.append(np.asarray(pt.raw("Coordinates"), dtype=np.float64)[hit])
            ms.append(np.asarray(pt.raw("Masses"), dtype=np.float64)[hit])
            found += int(hit.sum())
    if found != want.size:
        raise ValueError(f"follow: {want.size - found} of the ParticleIDs are not in "
                         f"{snap.path!r}")
    x, m = np.concatenate(xs), np.concatenate(ms)
    return m @ x / m.sum()


def _cosmic_time(snap):
    """Age of the universe at the snapshot's redshift (astropy.cosmology), or None."""
    om = float(snap.header.get("Omega0", 0.0))
    ol = float(snap.header.get("OmegaLambda", 0.0))
    h = float(snap.header.get("HubbleParam", 0.0))
    if not (om > 0 and h > 0):
        return None
    try:
        from astropy.cosmology import LambdaCDM

        return LambdaCDM(H0=100.0 * h, Om0=om, Ode0=ol).age(snap.redshift)
    except Exception:  # noqa: BLE001 - a label is not worth failing a movie for
        return None


def _frame_label(snap) -> str:
    """"t = 12.3 Myr", or "z = 2.000  (a = 0.3333, t = 3.2 Gyr)" for a cosmological run."""
    import astropy.units as u

    from .render import _NICE_TIMES, _nice

    cosmo = snap.redshift != 0.0 or float(snap.header.get("Omega0", 0.0)) != 0.0 or \
        float(snap.header.get("OmegaLambda", 0.0)) != 0.0
    if cosmo:
        age = _cosmic_time(snap)
        extra = f", t = {age.to_value(u.Gyr):.3g} Gyr" if age is not None else ""
        return f"z = {snap.redshift:.3f}  (a = {snap.time:.4g}{extra})"
    if snap.dimensionless:
        return f"t = {snap.time:.4g}"
    t_s = snap.time * snap.units["UnitTime_in_s"]
    if t_s == 0.0:
        return "t = 0"
    unit = _nice(abs(t_s), _NICE_TIMES, u.s)
    return f"t = {t_s / unit.to(u.s):.4g} {unit.to_string()}"


def _scale(images, log, vmin, vmax):
    """vmin, vmax over ``images`` (arrays in the displayed unit), keeping given values."""
    finite = np.concatenate([a[np.isfinite(a)].ravel() for a in images])
    if log:
        pos = finite[finite > 0]
        if vmax is None:
            if pos.size == 0:
                raise ValueError("movie: no pixel of the scale frames is > 0, so a log colour "
                                 "scale is impossible; use log=False (--linear) or give vmax")
            vmax = float(pos.max())
        if vmin is None:
            vmin = max(float(pos.min()) if pos.size else 0.0, _LOG_RANGE * vmax)
        if not 0 < vmin < vmax:
            raise ValueError(f"movie: a log scale needs 0 < vmin < vmax, got {vmin}, {vmax}")
    else:
        vmin = float(finite.min()) if vmin is None else vmin
        vmax = float(finite.max()) if vmax is None else vmax
        if not vmin < vmax:
            vmax = vmin + (abs(vmin) if vmin else 1.0)  # a uniform image: any range shows it
    return float(vmin), float(vmax)


def _label(field, kind, weight, unit):
    import astropy.units as u

    from .render import _DENSITY_NAMES

    if field.strip().lower() in _DENSITY_NAMES:
        name = "surface density $\\Sigma$" if kind == "projection" else "density $\\rho$"
    elif kind == "projection":
        name = f"{field} ({'integrated' if weight is None else f'{weight}-weighted'})"
    else:
        name = f"{field} (slice)"
    if unit == u.dimensionless_unscaled:
        return f"{name} (code units)"
    return f"{name} [{unit.to_string('latex_inline')}]"


def _write_frame(path, image, extent, *, label, time_label, title, cmap, log, vmin, vmax,
                 size, dpi, axis, metadata):
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import LogNorm, Normalize
    from matplotlib.figure import Figure

    data = np.asarray(image.value)
    norm = LogNorm(vmin=vmin, vmax=vmax, clip=True) if log else \
        Normalize(vmin=vmin, vmax=vmax, clip=True)
    shown = np.ma.masked_less_equal(data, 0.0) if log else data
    cm = matplotlib.colormaps[cmap].copy()
    cm = cm.with_extremes(bad=cm(0.0))  # empty pixels in the lowest colour
    fig = Figure(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_axes(_AX_BOX)
    im = ax.imshow(shown, origin="lower", extent=extent.value, cmap=cm, norm=norm,
                   interpolation="nearest")
    names = {"z": ("x", "y"), "x": ("y", "z"), "y": ("z", "x")}
    un, vn = names.get(axis, ("u", "v")) if isinstance(axis, str) else ("u", "v")
    import astropy.units as u

    lu = "(code units)" if extent.unit == u.dimensionless_unscaled else \
        f"[{extent.unit.to_string('latex_inline')}]"
    ax.set_xlabel(f"{un} {lu}")
    ax.set_ylabel(f"{vn} {lu}")
    cb = fig.colorbar(im, cax=fig.add_axes(_CB_BOX))
    cb.set_label(label)
    ax.text(0.03, 0.97, time_label, transform=ax.transAxes, ha="left", va="top", fontsize=11,
            color="white", bbox={"facecolor": "black", "alpha": 0.55, "edgecolor": "none",
                                 "pad": 3})
    fig.suptitle(title, fontsize=10, y=0.985)
    tmp = f"{path}.tmp-{os.getpid()}"
    try:
        fig.savefig(tmp, format="png", dpi=dpi, metadata=metadata)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _check_size(size):
    try:
        w, h = (int(s) for s in size)
    except (TypeError, ValueError):
        raise ValueError(f"size: expected (width, height) in pixels, got {size!r}") from None
    if w < 64 or h < 64 or w % 2 or h % 2 or (w, h) != tuple(size):
        raise ValueError(f"size: expected two even whole numbers >= 64 (H.264's yuv420p needs "
                         f"even sizes), got {size!r}")
    return w, h


def render_frames(output_dir, *, field: str = "density", axis="z", width=None, centre=None,
                  kind: str = "projection", resolution=512, vmin=None, vmax=None, out=None,
                  follow=None, log: bool = True, cmap: str = "viridis", ptype=None,
                  scale: str = "ends", base: str = "snapshot", depth=None, weight="mass",
                  movie=None, fps: int = 10, size=(800, 720), dpi: int = 100,
                  title: str | None = None) -> list[Path]:
    """Render one PNG per snapshot of a run on one colour scale; returns the frame paths.

    Parameters
    ----------
    output_dir : a run folder (its ``<base>_NNN.hdf5`` snapshots, in order) or a list of
        snapshot files.
    field, axis, kind, resolution, ptype, depth, weight, log, cmap : as for
        :func:`treesph.render.render_snapshot`.
    width, centre : the frame (numbers in code units, strings such as "10 kpc", or
        Quantities); default: the first snapshot's default frame, kept for every frame.
    vmin, vmax : the colour scale in the displayed unit; a missing one comes from the
        ``scale`` frames: "ends" (first and last, default), "first", "last" or "all".
    follow : None (fixed centre), "com" (the chosen particles' centre of mass in each
        snapshot) or ParticleIDs (their mass-weighted centre); not with ``centre``.
    out : frame folder (created), default ``OUTDIR/frames_<field>``.
    movie : optional ``.gif`` (Pillow) or ``.mp4`` (ffmpeg, when installed) path.
    fps, size, dpi, title : frames per second of the movie; frame size in pixels (even);
        resolution of the text; a title (default: the run folder and the field).
    """
    from .io import read_snapshot
    from .render import _default_frame, render_snapshot, rotation_matrix

    if kind not in ("projection", "slice"):
        raise ValueError(f"kind: expected 'projection' or 'slice', got {kind!r}")
    if scale not in ("ends", "first", "last", "all"):
        raise ValueError(f"scale: expected 'ends', 'first', 'last' or 'all', got {scale!r}")
    if follow is not None and centre is not None:
        raise ValueError("follow: give either a fixed centre or follow, not both")
    if not isinstance(field, str) or not field.strip():
        raise ValueError(f"field: expected a name, got {field!r}")
    size = _check_size(size)
    if not (isinstance(fps, (int, np.integer)) and fps > 0):
        raise ValueError(f"fps: expected a positive whole number, got {fps!r}")
    for name, v in (("vmin", vmin), ("vmax", vmax)):
        if v is not None and not math.isfinite(float(v)):
            raise ValueError(f"{name}: must be finite, got {v!r}")
    if movie is not None:
        mv = Path(os.fspath(movie))
        if mv.suffix.lower() not in (".gif", ".mp4"):
            raise ValueError(f"movie: expected a .gif or .mp4 file name, got {str(movie)!r}")
        if not mv.resolve().parent.is_dir():
            raise FileNotFoundError(f"movie: folder {str(mv.resolve().parent)!r} does not exist")
    files = _snapshots(output_dir, base)
    if out is None:
        root = Path(os.fspath(output_dir)) if isinstance(output_dir, (str, os.PathLike)) \
            else files[0].parent
        out = root / f"frames_{re.sub(r'[^A-Za-z0-9_.-]', '_', field.strip())}"
    out = Path(os.fspath(out))
    out.mkdir(parents=True, exist_ok=True)

    R = rotation_matrix(axis)
    first = read_snapshot(files[0])
    if width is None or (centre is None and follow is None):
        pos0, _ = _positions(first, ptype)
        dc, dw = _default_frame(pos0, R, float(first.box_size))
        width = dw if width is None else width
        if centre is None and follow is None:
            centre = dc

    def centre_of(k, snap):
        if follow is None:
            return centre
        return _follow_centre(snap if snap is not None else read_snapshot(files[k]), ptype,
                              follow)

    def render(k):
        snap = first if k == 0 else read_snapshot(files[k])
        img, ext = render_snapshot(files[k], field=field, axis=axis, width=width,
                                   center=centre_of(k, snap), kind=kind, resolution=resolution,
                                   out=None, ptype=ptype, depth=depth, weight=weight, log=log)
        return snap, img, ext

    cache = {}
    if vmin is None or vmax is None:
        picks = {"ends": [0, len(files) - 1], "first": [0], "last": [len(files) - 1],
                 "all": list(range(len(files)))}[scale]
        imgs = []
        for k in dict.fromkeys(picks):
            snap, img, ext = render(k)
            imgs.append(np.asarray(img.value))
            if scale != "all":
                cache[k] = (snap, img, ext)
        vmin, vmax = _scale(imgs, log, None if vmin is None else float(vmin),
                            None if vmax is None else float(vmax))
        del imgs
    vmin, vmax = float(vmin), float(vmax)
    if log and not 0 < vmin < vmax:
        raise ValueError(f"movie: a log scale needs 0 < vmin < vmax, got {vmin}, {vmax}")
    if not log and not vmin < vmax:
        raise ValueError(f"movie: needs vmin < vmax, got {vmin}, {vmax}")

    digits = max(4, len(str(len(files) - 1)))
    if title is None:
        src = output_dir if isinstance(output_dir, (str, os.PathLike)) else files[0].parent
        title = f"{Path(os.fspath(src)).name}: {field} ({kind}, axis {axis})" \
            if isinstance(axis, str) else f"{Path(os.fspath(src)).name}: {field} ({kind})"
    frames, records = [], []
    unit = None
    for k in range(len(files)):
        snap, img, ext = cache.pop(k) if k in cache else render(k)
        unit = img.unit
        tl = _frame_label(snap)
        path = out / f"frame_{k:0{digits}d}.png"
        meta = {"Software": "treesph", "treesph:vmin": repr(vmin), "treesph:vmax": repr(vmax),
                "treesph:unit": unit.to_string(), "treesph:log": str(bool(log)),
                "treesph:time": repr(float(snap.time)), "treesph:label": tl,
                "treesph:snapshot": os.path.basename(str(files[k]))}
        _write_frame(path, img, ext, label=_label(field, kind, weight, unit), time_label=tl,
                     title=title, cmap=cmap, log=log, vmin=vmin, vmax=vmax, size=size,
                     dpi=dpi, axis=axis, metadata=meta)
        frames.append(path)
        records.append({"frame": path.name, "snapshot": str(files[k]), "time": snap.time,
                        "redshift": snap.redshift, "label": tl})
        _log.info("frame %d/%d: %s (%s)", k + 1, len(files), path.name, tl)
    keep = {p.name for p in frames}
    for p in out.iterdir():  # frames of an earlier, longer series would join the movie
        if _FRAME_RE.match(p.name) and p.name not in keep:
            p.unlink()
    cmd = ffmpeg_command(out, movie if movie and str(movie).endswith(".mp4")
                         else out / "movie.mp4", fps=fps, digits=digits)
    manifest = {"frames": records, "field": field, "kind": kind, "axis": axis
                if isinstance(axis, str) else np.asarray(axis).tolist(),
                "vmin": vmin, "vmax": vmax, "unit": unit.to_string(), "log": bool(log),
                "size": list(size), "fps": fps, "ffmpeg": " ".join(cmd)}
    tmp = out / f"frames.json.tmp-{os.getpid()}"
    tmp.write_text(json.dumps(manifest, indent=1) + "\n")
    os.replace(tmp, out / "frames.json")
    _log.info("encode with: %s", " ".join(cmd))
    if movie is not None:
        _encode(frames, Path(os.fspath(movie)), fps, cmd)
    return frames


def _encode(frames, movie: Path, fps: int, cmd):
    """An animated GIF with Pillow, or an mp4 with ffmpeg if it is installed."""
    suffix = movie.suffix.lower()
    if suffix == ".gif":
        from PIL import Image

        imgs = [Image.open(f).convert("RGB") for f in frames]
        tmp = movie.with_name(movie.name + f".tmp-{os.getpid()}")
        try:
            imgs[0].save(tmp, format="GIF", save_all=True, append_images=imgs[1:],
                         duration=max(1, int(round(1000 / fps))), loop=0)
            os.replace(tmp, movie)
        finally:
            if tmp.exists():
                tmp.unlink()
        _log.info("wrote %s", movie)
        return
    if suffix == ".mp4":
        if shutil.which("ffmpeg") is None:
            _log.warning("movie: ffmpeg is not installed, so %s was not written; the frames "
                         "are there: %s", movie, " ".join(cmd))
            return
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            _log.warning("movie: ffmpeg failed (%s): %s", r.returncode,
                         r.stderr.strip().splitlines()[-1] if r.stderr.strip() else "")
            return
        _log.info("wrote %s", movie)
        return
    raise ValueError(f"movie: expected a .gif or .mp4 file name, got {str(movie)!r}")
